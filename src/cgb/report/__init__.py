"""Reporting runs: metrics, module diagnostics, tables, plots, the HTML report and exports."""
