# Synthetic nesting, wide: three levels, one root with three children, one of which holds two more.
# Every shape is generated at build time (tasks/input/procedural.py); coordinates in millimetres of the model.
name: synthetic-wide
title: "Synthetic nesting (wide): one shell, three children, two grandchildren"
provenance: >-
  Procedural, designed for nestcraft: a test configuration of several children per level (the paper's own
  synthetic configurations could not be found offline). Root: a flat-bottomed superellipsoid holding a rounded
  box (which holds two balls), a bumpy bean and a tilted lens. Levels that are cut open have flat bottoms, so
  that each stands on the table by itself.
licence: CC0-1.0 (generated from the parameters in this file)
procedural: true
options:
  faces: 120
  size_mm: 100
  paper: A3
  clearance_mm: 1.0
  seed: 0
  cut_attempts: 64  # cuts tried per level before giving up (the stability test refuses several)
structures:
  - name: shell
    source: {procedural: superellipsoid, radii_mm: [60, 45, 40], power: [2, 4]}
    colour: "#d9a0a0"
  - name: box
    source: {procedural: superellipsoid, radii_mm: [20, 14, 12], centre_mm: [-26, 10, 0], power: [3, 5]}
    colour: "#4fb0a0"
  - name: box-left
    source: {procedural: ellipsoid, radii_mm: [5.5, 5.5, 5.5], centre_mm: [-34, 10, 0]}
    colour: "#c05030"
  - name: box-right
    source: {procedural: ellipsoid, radii_mm: [5.5, 5.5, 5.5], centre_mm: [-18, 10, 0]}
    colour: "#c05030"
  - name: bean
    source: {procedural: bean, radii_mm: [20, 9, 9], centre_mm: [24, 14, 0], bend_deg: 60,
             bumps: {amplitude: 0.03, count: 10, frequency: 5, seed: 1}}
    colour: "#e0b040"
  - name: lens
    source: {procedural: lens, radii_mm: [12, 12, 5], centre_mm: [22, -22, 4], rotate_deg: [0, 30, 0]}
    colour: "#6a8fd0"
groups:
  box: {faces: 100}
  box-left: {faces: 40}
  box-right: {faces: 40}
  bean: {faces: 60}
  lens: {faces: 60}
