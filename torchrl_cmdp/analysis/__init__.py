"""Reading results: selection of configurations, confidence intervals, tables and figures."""
