"""Tests, one module per pipeline stage."""
