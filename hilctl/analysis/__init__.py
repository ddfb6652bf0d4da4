"""Post-run analysis of MCAP logs: the summary numbers and the paper-style figures."""
