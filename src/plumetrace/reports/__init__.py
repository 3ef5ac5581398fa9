"""Reports: figures and tables, reading files only (never training code)."""
