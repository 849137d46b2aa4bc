# The generated report (reports/index.md, reports/figures/).
n_verdict_images: 4   # rows of the Fig. 9-style verdict panel
