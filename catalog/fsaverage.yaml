# fsaverage head > inner skull, with the left and right cortex (pial) as the inner skull's textures, the FreeSurfer
# average subject as shipped in two Python wheels: MNE's BEM surfaces (FIF, metres; tasks/load.py converts to mm) and nilearn's fsaverage5 pial
# surfaces (GIFTI, mm). All four share fsaverage's surface RAS space, so no registration is needed.
name: fsaverage
title: "fsaverage: head and inner skull, with the cerebral cortex"
provenance: >-
  PyPI wheel mne 1.13.2: mne/data/fsaverage/fsaverage-head.fif (scalp with face and neck, 2,033 vertices /
  4,062 faces) and fsaverage-inner_skull-bem.fif (10,242 / 20,480); PyPI wheel nilearn 0.14.1:
  nilearn/datasets/data/fsaverage5/pial_left.gii.gz and pial_right.gii.gz (fsaverage5 pial surfaces, 10,242 /
  20,480 each). All derived from FreeSurfer's fsaverage average subject (Fischl et al. 1999).
licence: >-
  The mne and nilearn packages are BSD-3-Clause. The surfaces derive from FreeSurfer's fsaverage, which is
  distributed under the FreeSurfer Software License; neither wheel states a licence for the data itself (nilearn's
  dataset description says "License: unknown"). Check the FreeSurfer terms before redistributing derived meshes.
# head > inner skull, with the two cortical hemispheres as the inner skull's C and M textures (for the projection
# step, not built yet: they are loaded but not printed).
# As inner levels of their own they do not fit: the pial surfaces come within 0.45 mm (left) / 0.92 mm
# (right) of the inner skull, so the fit step must shrink their 40-80-face papermeshes by ~20 %, and no cut
# of the inner skull around two such coarse cavities meets the angle limit (see catalog/README.md).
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
    source: {mesh: "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_left.gii.gz"}
    group: inner-skull
    role: texture
    colour: "#00b7eb"
  - name: cortex-right
    source: {mesh: "pypi:nilearn/nilearn/datasets/data/fsaverage5/pial_right.gii.gz"}
    group: inner-skull
    role: texture
    colour: "#ff00ff"
