# Synthetic nesting, deep: four levels in one chain, with a sibling at levels 1 and 2.
# Every shape is generated at build time (tasks/input/procedural.py); coordinates in millimetres of the model.
name: synthetic-deep
title: "Synthetic nesting (deep): four levels, a sibling at two of them"
provenance: >-
  Procedural, designed for nestcraft: a test configuration of several levels (the paper's own synthetic
  configurations could not be found offline). level-0 > level-1 > level-2 > level-3, plus level-1-side (a
  bumpy bean) beside level-1 and level-2-side (a rounded box) beside level-2. Levels that are cut open have flat
  bottoms, so that each stands on the table by itself.
licence: CC0-1.0 (generated from the parameters in this file)
procedural: true
options:
  faces: 120
  size_mm: 90
  paper: A3
  clearance_mm: 1.0
  seed: 0
  cut_attempts: 64  # cuts tried per level before giving up (the stability test refuses several)
structures:
  - name: level-0
    source: {procedural: superellipsoid, radii_mm: [60, 50, 45], power: [2.5, 5]}
    colour: "#e8c3a0"
  - name: level-1
    source: {procedural: superellipsoid, radii_mm: [36, 32, 30], centre_mm: [-14, 0, 0], power: [2, 4]}
    colour: "#d9a0a0"
  - name: level-1-side
    source: {procedural: bean, radii_mm: [16, 9, 9], centre_mm: [40, -4, 0], rotate_deg: [0, 0, 90], bend_deg: 60,
             bumps: {amplitude: 0.04, count: 10, frequency: 5, seed: 4}}
    colour: "#4fb0a0"
  - name: level-2
    source: {procedural: superellipsoid, radii_mm: [18, 16, 15], centre_mm: [-23, -5, 0], power: [2, 4]}
    colour: "#6a8fd0"
  - name: level-2-side
    source: {procedural: superellipsoid, radii_mm: [6, 6, 6], centre_mm: [2, 12, 3], power: 3}
    colour: "#e0b040"
  - name: level-3
    source: {procedural: ellipsoid, radii_mm: [7, 7, 7], centre_mm: [-24, -5, 1],
             bumps: {amplitude: 0.05, count: 12, frequency: 6, seed: 7}}
    colour: "#b07cc0"
groups:
  level-1: {faces: 110}
  level-1-side: {faces: 50}
  level-2: {faces: 80}
  level-2-side: {faces: 40}
  level-3: {faces: 40}
