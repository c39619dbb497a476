"""Analysis of results: metrics, figures and reports."""
