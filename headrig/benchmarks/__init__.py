"""Benchmarks (``headrig bench AREA``) and the scene fixtures they share with the tests."""
