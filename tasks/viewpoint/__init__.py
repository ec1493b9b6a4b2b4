"""Step d, viewpoint: viewpoint entropy (Vázquez et al. 2001) ranks the views of each inner level."""
