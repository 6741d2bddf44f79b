"""Benchmarks run by `npfield-wb bench ...`; each returns a JSON-ready dict of measured figures."""
