"""Benchmarks (``make bench``): every ``benchmarks/bench_*.py`` module has a
``run()`` that measures relief against its reference side by side in one
process, after warm-up, and returns rows ``(name, ours_s, reference_s)``; the
harness prints the ratio ours / reference. No timing is asserted anywhere."""
