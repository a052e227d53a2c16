//! Keeps freed memory in the process. A training step allocates and frees buffers of tens of MB
//! (activations, im2col matrices, gradients); glibc's malloc hands such memory back to the
//! kernel and then page-faults it in again, zeroed, on the next step. Measured on the per-op
//! probe (`examples/kernel_probe.rs`): 5.9 s of 13.6 s were system time; a 1 GiB top pad cut
//! that to 0.7 s (docs/BENCHMARKS.md). The cost is that up to that much freed memory stays
//! resident.

/// Bytes glibc keeps at the top of the heap instead of returning them (`M_TOP_PAD`).
pub const TOP_PAD: i32 = 1 << 30;

/// Call once at program start (binaries and benchmarks); a no-op off glibc.
pub fn retain_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only sets an allocator parameter; it is called before heavy allocation.
    unsafe {
        libc::mallopt(libc::M_TOP_PAD, TOP_PAD);
    }
}
