"""The paper's simulation (Table 1) and its rate channel, reproduced through the real pipeline; the
claims table and figures (`scripts/paper_figures`, `python -m tools.paper_figures`)."""
