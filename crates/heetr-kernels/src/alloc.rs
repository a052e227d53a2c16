//! Allocation on the kernels' hot paths: outputs built without a zeroing pass ([`par_collect`])
//! and freed memory kept in the process ([`retain_freed_memory`]).
//!
//! Freed memory: a training step allocates and frees buffers of tens of MB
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

/// A vector of `len` floats built in parallel: chunk `i` (`chunk` floats, the last one shorter)
/// holds the values `items(i)` yields, which must be exactly as many. A `vec![0.0; len]` that
/// the kernel then overwrites costs a memset on the caller's thread while the pool waits
/// (memset was 4.7 % of the uncached eval step's samples; docs/BENCHMARKS.md).
///
/// # Panics
/// When `items(i)` yields fewer values than its chunk holds (the vector is then never built).
pub(crate) fn par_collect<I>(
    len: usize,
    chunk: usize,
    min_len: usize,
    items: impl Fn(usize) -> I + Sync,
) -> Vec<f32>
where
    I: Iterator<Item = f32>,
{
    use rayon::prelude::*;
    let mut v = Vec::with_capacity(len);
    v.spare_capacity_mut()[..len]
        .par_chunks_mut(chunk.max(1))
        .with_min_len(min_len.max(1))
        .enumerate()
        .for_each(|(i, dst)| {
            let mut n = 0;
            for (d, x) in dst.iter_mut().zip(items(i)) {
                d.write(x);
                n += 1;
            }
            assert_eq!(n, dst.len(), "par_collect: chunk {i} short");
        });
    // SAFETY: every chunk wrote all its elements (counted above; a short one panics, and the
    // panic reaches this thread before this line).
    unsafe { v.set_len(len) };
    v
}

#[cfg(test)]
mod tests {
    #[test]
    fn par_collect_fills_every_chunk_in_order() {
        let v = super::par_collect(10, 4, 1, |i| (0..4).map(move |j| (i * 4 + j) as f32));
        assert_eq!(v, (0..10).map(|x| x as f32).collect::<Vec<_>>());
    }

    #[test]
    #[should_panic(expected = "short")]
    fn a_short_chunk_panics() {
        super::par_collect(10, 4, 1, |_| std::iter::once(1.0));
    }
}
