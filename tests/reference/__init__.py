"""Reference implementations and independent references that tests (and
benchmarks' peers) compare the library's production paths with: brute
force, analytic scenes, the seed's formulas applied literally."""
