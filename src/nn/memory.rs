//! Returning the learner's freed CPU buffers to the system between updates.
//!
//! libtorch's CPU allocator is plain `malloc`. glibc serves blocks above its
//! mmap threshold with fresh mappings and smaller ones from the heap, whose
//! free space stays resident; the threshold adapts upward to the largest
//! block freed (up to 32 MiB), so after the first update nearly every
//! activation comes from the heap. One update frees and reallocates
//! thousands of them in a different order each pass, the free space
//! fragments and the heap grows: measured with `drive bench learner`'s
//! memory line at paper sizes, peak RSS rose from 1.98 GiB in the first
//! update to 2.7-2.85 GiB by the third, with the same live tensors. Handing
//! the free pages back after each update holds it at 2.0-2.1 GiB. (Serving
//! every block of 1 MiB or more by mmap gets 1.9 GiB, but costs 40% more
//! time in behavior learning, whose many 3 MiB activations then each pay
//! for a fresh mapping.)

/// Hands the heap's free pages back to the system (glibc's `malloc_trim`),
/// so that the next update's peak is its live tensors, not the previous
/// update's fragments. A no-op on other C libraries.
pub fn release_free_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks glibc's own free lists; it takes no
    // pointer and may be called from any thread at any time.
    unsafe {
        libc::malloc_trim(0);
    }
}
