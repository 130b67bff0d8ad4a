"""Evaluation reports: the results-record format, OTB/VOT-style curves, their plots and the HTML report."""
