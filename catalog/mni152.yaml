# MNI152 brain > left and right lateral ventricles, from the ICBM 2009a symmetric T1 template that the nilearn
# wheel ships (skull-stripped, 1 mm grid). Surfaces are extracted at build time; nothing is committed.
name: mni152
title: "MNI152: brain and lateral ventricles"
provenance: >-
  PyPI wheel nilearn 0.14.1: nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz, the
  ICBM 2009a nonlinear symmetric T1 average (Fonov et al. 2009, 2011), brain-extracted, uint8, 197x233x189 at
  1 mm in MNI space. Brain = T1 > 51 (0.2 of the maximum, nilearn's own mask rule), filled; ventricles = dark
  (T1 < 90) voxels at least 6 mm inside that brain, one component per side, both sides one papermesh.
licence: >-
  nilearn is BSD-3-Clause, but its dataset description states "License: unknown" for this template. The template
  comes from the McConnell Brain Imaging Centre (MNI, McGill); its terms are not included in the wheel, so check
  them before redistributing derived meshes.
# The brain is cut flat 20 mm above its lowest point (the cerebellum's underside): on its rounded base every
# cut rolled 19 degrees in the stability test. Both ventricles are one papermesh (58 faces, 38 x 49 x 18 mm at
# 100 mm): they come within 3 mm of each other at the midline, too close for two papermeshes with the paper
# clearance between them, so the approximation bridges them there.
options:
  faces: 150
  size_mm: 100
  paper: A3
  clearance_mm: 1.0
  seed: 0
structures:
  - name: brain
    source:
      volume: "pypi:nilearn/nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
      above: 51
      fill: 3d
      flat_base_mm: 20
    colour: "#d9a0a0"
    # Its own folded surface printed on its papermesh (step g), clipped 0-4 mm below the paper: gyral crowns
    # (cut open at the paper) full cyan, sulci fading with depth. Inflation's ramp ran from -3 to 25 mm, which
    # left the whole surface (within 2 mm of the paper) nearly full cyan.
    detail: true
    ink: C
    mode: clipping
    near_mm: 0
    far_mm: 4
  # The seeds are voxels of each ventricle's body: dark voxels at least 6 mm inside the brain, the component
  # at the seed, closed by 3 mm (2 mm leaves a handle).
  - name: ventricle-left
    source:
      volume: "pypi:nilearn/nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
      below: 90
      inside: {above: 51, fill: 3d}
      inside_margin_mm: 6
      component_at_mm: [-10, -13, 20]
      closing_mm: 3
    group: ventricles
    colour: "#5b9bd5"
  - name: ventricle-right
    source:
      volume: "pypi:nilearn/nilearn/datasets/data/mni_icbm152_t1_tal_nlin_sym_09a_converted.nii.gz"
      below: 90
      inside: {above: 51, fill: 3d}
      inside_margin_mm: 6
      component_at_mm: [10, -13, 20]
      closing_mm: 3
    group: ventricles
    colour: "#5b9bd5"
groups:
  ventricles: {faces: 60}
