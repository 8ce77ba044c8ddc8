"""Headless whole-pipeline runs that build their own arm and hand: the 50-cycle validation."""
