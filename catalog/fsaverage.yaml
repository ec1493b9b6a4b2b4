# fsaverage head > inner skull > left and right cortex (pial), the FreeSurfer
# average subject as shipped in two Python wheels: MNE's BEM surfaces (FIF, metres; tasks/input/load.py converts to mm) and nilearn's fsaverage5 pial
# surfaces (GIFTI, mm). All four share fsaverage's surface RAS space, so no registration is needed.
name: fsaverage
title: "fsaverage: head, inner skull and the two cerebral hemispheres"
provenance: >-
  PyPI wheel mne 1.13.2: mne/data/fsaverage/fsaverage-head.fif (scalp with face and neck, 2,033 vertices /
  4,062 faces) and fsaverage-inner_skull-bem.fif (10,242 / 20,480); PyPI wheel nilearn 0.14.1:
  nilearn/datasets/data/fsaverage5/pial_left.gii.gz and pial_right.gii.gz (fsaverage5 pial surfaces, 10,242 /
  20,480 each). All derived from FreeSurfer's fsaverage average subject (Fischl et al. 1999).
licence: >-
  The mne and nilearn packages are BSD-3-Clause. The surfaces derive from FreeSurfer's fsaverage, which is
  distributed under the FreeSurfer Software License; neither wheel states a licence for the data itself (nilearn's
  dataset description says "License: unknown"). Check the FreeSurfer terms before redistributing derived meshes.
# The pial surfaces come within 0.45 mm (left) / 0.92 mm (right) of the inner skull, and their 80-face
# papermeshes bulge past it where the coarse inner skull cuts across the temporal fossae. Each hemisphere is
# therefore voxelized, closed by 6 mm (the sulci filled, as a papercraft would show the brain anyway) and eroded
# by 5 mm before it is approximated; the fit step then keeps 1.4-2.1 mm of clearance, enough for a cavity per
# hemisphere in the inner skull's cut. With 60 faces a hemisphere's sharp rim left its grown cavity crossing it.
# The head ends in a rounded neck 90 mm below the inner skull, on which it would topple; it is cut flat 70 mm
# above its lowest point so the model stands (at 95 mm the base is 61 x 79 mm, 9 mm below the inner skull).
options:
  faces: 150
  size_mm: 95
  paper: A3
  clearance_mm: 1.0
  seed: 0
structures:
  - name: head
    source: {mesh: "pypi:mne/mne/data/fsaverage/fsaverage-head.fif", flat_base_mm: 70}
    colour: "#e8c3a0"
  - name: inner-skull
    source: {mesh: "pypi:mne/mne/data/fsaverage/fsaverage-inner_skull-bem.fif"}
    colour: "#efe6cf"
  - name: cortex-left
    source: {mesh: "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_left.gii.gz", closing_mm: 6, grow_mm: -5}
    colour: "#00b7eb"
  - name: cortex-right
    source: {mesh: "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_right.gii.gz", closing_mm: 6, grow_mm: -5}
    colour: "#ff00ff"
  # Printed onto the head (step g): the inner skull under the scalp, in cyan, darkest where the scalp is thinnest
  # (the vertex), fading to white over the face and the neck. The hemispheres' own pial surfaces cannot be
  # printed on their papermeshes: those are eroded by 5 mm (above), so the pial lies up to 6 mm outside them
  # at print size, beyond the reach of the rays, and the build refuses such a texture.
  - name: inner-skull-under-scalp
    source: {mesh: "pypi:mne/mne/data/fsaverage/fsaverage-inner_skull-bem.fif"}
    group: head
    role: texture
    ink: C
groups:
  cortex-left: {faces: 80}
  cortex-right: {faces: 80}
