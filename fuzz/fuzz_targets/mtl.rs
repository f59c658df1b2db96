#![no_main]
//! Fuzz target: the body is `kdtrace::fuzzing::mtl`, which the tests also replay.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kdtrace::fuzzing::mtl(data));
