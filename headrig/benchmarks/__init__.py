"""Benchmarks behind `headrig bench AREA --json`."""
