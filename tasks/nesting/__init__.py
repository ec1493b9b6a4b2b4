"""Step c, hierarchy: which papermesh encloses which, and inner papermeshes fitted inside their parents."""
