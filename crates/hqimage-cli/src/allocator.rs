//! How the process's allocator hands memory back to the system.
//!
//! The numeric code allocates and frees many arrays of a few hundred kilobytes to a
//! few megabytes (spectra, pyramid levels, warped frames). glibc's malloc serves each
//! of these by a fresh `mmap` at first and gives freed memory back at once, so the
//! next array of that size faults its pages in again and, with worker threads, every
//! `munmap` shoots down the other cores' TLBs: in a one-shot `hqimage register` of two
//! 256 x 256 images much of the time went to the kernel. Serving such arrays from the
//! heap and keeping freed memory for reuse removes most of that. With the faster
//! phase correlation of `register::fft2` it took the median time of `hqimage
//! register --method phase` over the 988 pairs of `cargo xtask peers` from 122.0 to
//! 101.5 ms (old and new builds run the same day, 2 cores). A short-lived
//! program loses nothing by keeping the memory until it exits.

/// Largest allocation served from the heap rather than by its own `mmap`, bytes:
/// glibc's ceiling for this setting on 64-bit systems (32 MiB).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MMAP_THRESHOLD: libc::c_int = 32 << 20;
/// Free memory at the top of the heap kept for reuse instead of being returned to
/// the system, bytes.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const TRIM_THRESHOLD: libc::c_int = 256 << 20;

/// Tells glibc's malloc to serve large arrays from the heap and keep freed memory
/// (see the module docs). Elsewhere a no-op; a setting glibc refuses leaves its
/// default, which is only slower.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes malloc's tuning parameters; it is called before
    // any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD);
        libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD);
    }
}
