#![no_main]
//! Fuzz target: the body is `kdtrace::fuzzing::trees`, which the tests also replay.

libfuzzer_sys::fuzz_target!(|data: &[u8]| kdtrace::fuzzing::trees(data));
