"""Step b, approximation: each group becomes a coarse closed genus-0 papermesh within a face budget."""
