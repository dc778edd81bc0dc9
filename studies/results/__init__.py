"""Results of runs: metrics, figures, the reproduction report, and the owned output directories."""
