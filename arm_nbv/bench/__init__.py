"""Benchmarks behind ``arm-nbv bench NAME``: each prints a table, then one JSON line."""
