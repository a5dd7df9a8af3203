"""Studies: many closed-loop runs from a spec (Monte Carlo draws, grids, cases), executed on
local processes or a Dask cluster, with resumable results, summaries and plots."""
