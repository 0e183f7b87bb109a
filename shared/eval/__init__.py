"""Evaluation as in the paper: experiment plans over seeds, IQM and CIs, tables and figures."""
