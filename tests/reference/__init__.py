"""Reference implementations that tests (and benchmarks' peers) compare the
library's production paths with."""
