"""Reproductions of published results (the seed paper, Xu et al. 2019)."""
