"""Baseline identifiers the MLOS-ELM is compared with: RLS (rls.py) and EME (eme.py)."""
