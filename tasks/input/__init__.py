"""Step a, input: mesh files and segmentation volumes into closed surfaces per structure."""
