"""Print: pages at real size, duplex PDF, SVG layers for plotters, output files and previews."""
