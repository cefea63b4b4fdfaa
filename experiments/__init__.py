"""Experiments and benchmarks of ENS-LSR."""
