"""Benchmarks behind `assist bench NAME --json`."""
