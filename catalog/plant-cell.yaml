# A plant cell: cell wall > cytoplasm (inside the plasma membrane) > nucleus > nucleolus, with a central vacuole
# and three chloroplasts beside the nucleus in the cytoplasm. Generated at build time (tasks/input/procedural.py).
# Coordinates are real millimetres: the cell is 60 x 40 x 40 um (0.060 x 0.040 x 0.040 mm); the build scales the
# whole model to size_mm, 1.67 mm per um at 100 mm.
name: plant-cell
title: "Plant cell: wall, cytoplasm, nucleus and nucleolus, vacuole, chloroplasts (procedural)"
provenance: >-
  Procedural: no measured plant-cell surface model is available offline (no Debian or PyPI data package ships
  one), so every structure is a generated shape with textbook proportions of a leaf mesophyll cell: a 60 x 40 x
  40 um cell wall (rounded box), the plasma membrane 4 um inside it, a central vacuole of a fifth of the
  cytoplasm's volume, a 10 x 12 x 12 um nucleus with a 5 um nucleolus, and three 7 x 2.2 um lens-shaped
  chloroplasts. Schematic, not measured: the wall gap is exaggerated (real walls are 0.1 to 1 um thick), real
  vacuoles fill more of the cell, and the organelles sit in a row along the long axis, at least 2.6 um (4.3 mm
  at print scale) apart, so that one cut opens all of them and every cap between them can be folded.
licence: CC0-1.0 (generated from the parameters in this file)
procedural: true
options:
  faces: 120
  size_mm: 100  # the largest single patch (a cytoplasm half) must fit one A3 page
  paper: A3
  clearance_mm: 1.0
  seed: 0
  cut_attempts: 64  # cuts tried per level before giving up (the stability test refuses several)
structures:
  - name: cell-wall
    source: {procedural: superellipsoid, radii_mm: [0.030, 0.020, 0.020], power: 4}
    colour: "#7fbf5f"
  - name: cytoplasm  # bounded by the plasma membrane
    source: {procedural: superellipsoid, radii_mm: [0.026, 0.016, 0.016], power: 4}
    colour: "#e8e4b8"
  # The organelles lie in a row along the cell's long (x) axis, so that one cut along it opens every one of them.
  - name: vacuole
    source:
      procedural: superellipsoid
      radii_mm: [0.010, 0.012, 0.012]
      centre_mm: [0.004, 0.0, 0.0]
      power: 3
      bumps: {amplitude: 0.03, count: 8, frequency: 5, seed: 2}
    colour: "#a8c8e8"
  - name: nucleus
    source: {procedural: superellipsoid, radii_mm: [0.005, 0.006, 0.006], centre_mm: [-0.0136, 0.0, 0.0],
             power: [2, 4]}  # flattened top and bottom: cut open, it must stand by itself
    colour: "#b07cc0"
  - name: nucleolus
    source: {procedural: ellipsoid, radii_mm: [0.0025, 0.0025, 0.0025], centre_mm: [-0.0136, 0.0, 0.0]}
    colour: "#6a3d80"
  # Lens-shaped chloroplasts (z is the thin axis), turned to face the end walls: one beyond the nucleus, two
  # beyond the vacuole.
  - name: chloroplast-1
    source: {procedural: lens, radii_mm: [0.0035, 0.0035, 0.0011], centre_mm: [-0.0223, 0.0, 0.0],
             rotate_deg: [0, 90, 0]}
    colour: "#2e8b3a"
  - name: chloroplast-2
    source: {procedural: lens, radii_mm: [0.0035, 0.0035, 0.0011], centre_mm: [0.0177, 0.0, 0.0],
             rotate_deg: [0, 90, 0]}
    colour: "#2e8b3a"
  - name: chloroplast-3
    source: {procedural: lens, radii_mm: [0.0035, 0.0035, 0.0011], centre_mm: [0.0225, 0.0, 0.0],
             rotate_deg: [0, 90, 0]}
    colour: "#2e8b3a"
  # Printed onto the cytoplasm (step g), not folded: three small organelles near the plasma membrane, one
  # texture each (at most three inks per papermesh), procedural like the rest: a mitochondrion (a bent
  # 5 x 2 um bean, cyan), a Golgi stack (a 5 um disc, 1.2 um thick, magenta) and a peroxisome (a 1.6 um ball,
  # yellow), above the vacuole and beside the nucleus.
  - name: mitochondrion
    source: {procedural: bean, radii_mm: [0.0025, 0.001, 0.001], centre_mm: [0.002, 0.005, 0.0135],
             bend_deg: 60}
    group: cytoplasm
    role: texture
    ink: C
  - name: golgi
    source: {procedural: lens, radii_mm: [0.0025, 0.0025, 0.0006], centre_mm: [-0.012, -0.004, 0.012],
             rotate_deg: [20, 0, 0]}
    group: cytoplasm
    role: texture
    ink: M
  - name: peroxisome
    source: {procedural: ellipsoid, radii_mm: [0.0008, 0.0008, 0.0008], centre_mm: [-0.005, 0.011, 0.011]}
    group: cytoplasm
    role: texture
    ink: Y
groups:
  vacuole: {faces: 100}
  nucleus: {faces: 60}
  # the small organelles (8-12 mm across at print scale) with 3 mm edges: 24 faces each, not 8
  nucleolus: {faces: 24, min_edge_mm: 3}
  chloroplast-1: {faces: 24, min_edge_mm: 3}
  chloroplast-2: {faces: 24, min_edge_mm: 3}
  chloroplast-3: {faces: 24, min_edge_mm: 3}
