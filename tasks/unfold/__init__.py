"""Step h, unfolding: each piece into one overlap-free patch with tabs, folds and edge labels."""
