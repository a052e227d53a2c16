"""Groups two `perf report --no-children --sort dso,symbol --stdio` outputs (by default the paper
and the small model's training step) into the categories of docs/BENCHMARKS.md's "Where the time
goes now", as a markdown table.
Usage: python3 benches/profile_groups.py A.txt B.txt ["label A" "label B"]"""
import sys, re
cats = [("implicit-GEMM microkernel (conv_avx2::kernel)", r"conv_avx2::kernel"),
        ("gemm crate microkernel (im2col path, transformer)", r"gemm_f32::microkernel"),
        ("gemm crate packing and dispatch", r"gemm_common|gemm_f32|gemm::"),
        # Map::fold: the iterator loops of kernels::alloc::par_collect (conv output, norms, pool)
        ("HEETR kernels' passes (packing, col2im, norms, layout: rayon closures)", r"pack_runs|core::ops::function|heetr_core::kernels|heetr_kernels|rayon::iter|adapters::map::Map<I,F>"),
        ("memset / memmove (libc)", r"__mem(set|move|cpy)"),
        ("kernel (page faults, scheduling)", r"\[k\]"),
        ("random numbers (crops, dropout keys, init)", r"random|distribution|Distribution|chacha|ChaCha|dropout"),
        ("burn-flex ops (elementwise, matmul glue, copies)", r"burn_flex|macerator|burn_std|burn_autodiff|burn_"),
        ]
def group(path):
    tot = {c: 0.0 for c, _ in cats}; tot["other"] = 0.0
    for line in open(path):
        m = re.match(r"\s+([0-9.]+)%\s+(\S+)\s+(.*)", line)
        if not m: continue
        pct, dso, sym = float(m.group(1)), m.group(2), m.group(3)
        s = dso + " " + sym
        for c, rx in cats:
            if re.search(rx, s):
                tot[c] += pct; break
        else:
            tot["other"] += pct
    return tot
a, b = group(sys.argv[1]), group(sys.argv[2])
la, lb = sys.argv[3:5] if len(sys.argv) >= 5 else ("paper, batch 2", "small, batch 16")
print(f"| share of samples | {la} | {lb} |\n|---|---|---|")
for c in list(a):
    print(f"| {c} | {a[c]:.1f} % | {b[c]:.1f} % |")
