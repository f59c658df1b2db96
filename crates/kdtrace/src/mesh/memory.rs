//! Room for a loader's large output arrays, backed by huge pages where the kernel offers them.
//!
//! A mesh is bigger than the binary PLY it comes from (a 13-byte face record becomes a 40-byte
//! [`Face`](super::Face)), and all of it is fresh memory. With 4 KiB pages the kernel takes a
//! page fault, zeroes a page and books it for every 4 KiB written: for the load bench's 25 MB
//! file that was two thirds of the load's CPU time, more than the decoding. Transparent huge
//! pages take one fault per 2 MiB. Linux's usual setting (`transparent_hugepage=madvise`) gives
//! them only to memory that asks, so a large reservation asks (`madvise(MADV_HUGEPAGE)`).
//! Elsewhere, or where the kernel says no, the memory is simply ordinary pages.

use rayon::prelude::*;
use std::ops::Range;

/// The huge-page size of x86-64 and of arm64 with 4 KiB pages; only whole, aligned huge pages
/// inside a reservation can be backed by one, so the request is trimmed to them.
const HUGE_PAGE: usize = 2 << 20;

/// Reserves room for `additional` more elements of `v`, as [`Vec::reserve`] does, and asks for
/// huge pages behind the room that is large enough.
pub(super) fn reserve<T>(v: &mut Vec<T>, additional: usize) {
    v.reserve(additional);
    let spare = v.spare_capacity_mut();
    advise_huge(spare.as_mut_ptr() as usize, size_of_val(spare));
}

/// Appends `count` values to `v`, made on all threads in chunks of `chunk`: `items(range)`
/// yields the values numbered `range` (counting from the first appended), in order, and each
/// chunk writes them straight into the reserved room, so the output is never copied.
///
/// Panics, appending nothing, if `items` yields fewer values than its range holds.
pub(super) fn par_extend<T, I>(
    v: &mut Vec<T>,
    count: usize,
    chunk: usize,
    items: impl Fn(Range<usize>) -> I + Sync,
) where
    T: Send,
    I: Iterator<Item = T>,
{
    reserve(v, count);
    let start = v.len();
    v.spare_capacity_mut()[..count]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(k, out)| {
            let first = k * chunk.max(1);
            let (len, mut written) = (out.len(), 0);
            for (slot, item) in out.iter_mut().zip(items(first..first + len)) {
                slot.write(item);
                written += 1;
            }
            assert_eq!(written, len, "too few items for {first}..");
        });
    // SAFETY: the chunks cover [start, start + count) of the reserved room, and each chunk
    // has written every one of its slots (or panicked, and then this line is not reached: the
    // values written are leaked, never read). Exercised by `tests::par_extend_*`.
    unsafe { v.set_len(start + count) };
}

#[cfg(target_os = "linux")]
fn advise_huge(start: usize, bytes: usize) {
    let first = start.next_multiple_of(HUGE_PAGE);
    let end = (start + bytes) / HUGE_PAGE * HUGE_PAGE;
    // Too small to hold a whole huge page: nothing to ask for.
    if end <= first {
        return;
    }
    // SAFETY: [first, end) lies inside the vector's spare capacity, memory it owns and that
    // holds no values yet. MADV_HUGEPAGE changes how the kernel backs those pages, never what
    // they hold, and passes no pointer the kernel writes through. A refusal (no transparent
    // huge pages in this kernel, or turned off) leaves them ordinary pages, so the result is
    // ignored. Exercised by `tests::reserved_memory_holds_what_is_written` and by every load
    // of a large mesh (`tests/loader.rs`).
    unsafe {
        libc::madvise(first as *mut libc::c_void, end - first, libc::MADV_HUGEPAGE);
    }
}

#[cfg(not(target_os = "linux"))]
fn advise_huge(_start: usize, _bytes: usize) {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reserved_memory_holds_what_is_written() {
        // Large enough to ask for huge pages, appended to a vector that already holds values.
        let n = 3 * HUGE_PAGE / size_of::<u64>();
        let mut v: Vec<u64> = (0..1000).collect();
        reserve(&mut v, n);
        assert!(v.capacity() >= 1000 + n);
        v.extend(1000..1000 + n as u64);
        assert!(v.iter().enumerate().all(|(i, &x)| x == i as u64));
        // Small reservations and zero-sized types ask for nothing and still reserve.
        let mut small: Vec<u8> = Vec::new();
        reserve(&mut small, 10);
        assert!(small.capacity() >= 10);
        let mut unit: Vec<()> = Vec::new();
        reserve(&mut unit, n);
        unit.extend(std::iter::repeat_n((), n));
        assert_eq!(unit.len(), n);
    }

    #[test]
    fn par_extend_appends_in_order_on_any_thread_count() {
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            for (count, chunk) in [(0, 4), (1, 4), (10, 3), (100_000, 1 << 12), (7, 100)] {
                let mut v: Vec<String> = vec!["before".into()];
                pool.install(|| par_extend(&mut v, count, chunk, |r| r.map(|i| i.to_string())));
                assert_eq!(v.len(), 1 + count);
                assert_eq!(v[0], "before");
                assert!(v[1..].iter().enumerate().all(|(i, s)| *s == i.to_string()));
            }
        }
    }

    #[test]
    fn par_extend_with_too_few_items_panics_and_appends_nothing() {
        let mut v = vec![1u32, 2];
        let short = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            par_extend(&mut v, 100, 8, |r| r.filter(|&i| i != 50).map(|i| i as u32));
        }));
        assert!(short.is_err());
        assert_eq!(v, [1, 2]);
    }
}
