"""Pure metrics, calibration maths, tables, plots and reports; the studies that orchestrate runs live in
``hybrid_tio.eval.studies``."""
