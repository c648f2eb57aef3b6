"""Studies: orchestrate runs and training through the runner, then score them with the pure metrics of
``hybrid_tio.eval`` (imports point down: studies -> app, learned, eval metrics -> core)."""
