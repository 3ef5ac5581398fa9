"""Evaluation: fixed episode suites, KPIs with confidence intervals, tables."""
