"""Benchmarks of mmdesign against their peers (``make bench``; see bench/run.py)."""
