"""Benchmark sections for ``handteach bench`` (see handteach.commands.bench)."""
