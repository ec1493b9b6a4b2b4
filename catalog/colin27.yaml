# Colin27 head > brain > thalamus, left and right striatum (caudate + putamen), left and right hippocampus,
# from Debian's mricron-data (MNI Colin27 T1 template, its brain extraction, and the AAL atlas on the
# same 1 mm grid). Surfaces are extracted at build time; nothing is committed.
name: colin27
title: "Colin27: head, brain, the deep grey nuclei and the hippocampi"
provenance: >-
  Debian package mricron-data (/usr/share/mricron/templates): ch2.nii.gz (Colin Holmes' 27-scan average T1,
  MNI), ch2bet.nii.gz (its brain extraction) and aal.nii.gz (Automated Anatomical Labeling atlas, Tzourio-Mazoyer
  et al. 2002; ids from aal.nii.txt). All three share one grid and affine, so no registration is needed.
licence: >-
  Debian packaging BSD-3-Clause; the Colin27 template and the AAL atlas are distributed for research and teaching
  by the MNI and GIN-IMN (check their terms before redistributing derived meshes).
options:
  faces: 150
  size_mm: 85
  paper: A3
  clearance_mm: 1.0
  seed: 0
  cut_attempts: 12  # per level; the brain needs them: its five children are coarse and close together
structures:
  - name: head
    source: {volume: "deb:mricron-data/templates/ch2.nii.gz", above: 15, fill: slices, closing_mm: 6}
    colour: "#e8c3a0"
  - name: brain
    source: {volume: "deb:mricron-data/templates/ch2bet.nii.gz", above: 0, fill: 3d, closing_mm: 3}
    colour: "#d9a0a0"
  # Printed onto the brain (step g): three lobes as sets of AAL regions, both hemispheres each (ids from
  # aal.nii.txt): frontal 1-28 (precentral, frontal gyri, rolandic operculum, supplementary motor area,
  # olfactory, gyrus rectus), temporal 79-90 (Heschl, superior, middle and inferior temporal gyri and poles),
  # occipital 43-54 (calcarine, cuneus, lingual, occipital gyri). Parietal lobe, insula, cingulum, cerebellum
  # and the deep nuclei stay unprinted: at most three inks per papermesh.
  - name: frontal-lobe
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14,
             15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 26, 27, 28], largest_component: false}
    group: brain
    role: texture
    ink: C
  - name: temporal-lobe
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [79, 80, 81, 82, 83, 84, 85, 86, 87, 88, 89, 90],
             largest_component: false}
    group: brain
    role: texture
    ink: M
  - name: occipital-lobe
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [43, 44, 45, 46, 47, 48, 49, 50, 51, 52, 53, 54],
             largest_component: false}
    group: brain
    role: texture
    ink: Y
  # The nuclei are eroded (grow_mm < 0) so that the papermeshes of touching nuclei (caudate on the thalamus,
  # the hippocampal tail under the pulvinar) keep the clearance. Caudate and putamen join at the striatum's
  # head, so each side's pair is one papermesh; the two thalami touch at the midline and make one.
  - name: thalamus
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [77, 78], largest_component: false,
             grow_mm: -1.5}
    colour: "#00b7eb"
  - name: caudate-left
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [71], grow_mm: -1.0}
    group: striatum-left
    detail: true  # printed on the striatum's papermesh in C
    ink: C
    colour: "#ff00ff"
  - name: putamen-left
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [73], grow_mm: -1.0}
    group: striatum-left
    detail: true  # printed on the striatum's papermesh in M
    ink: M
    colour: "#ff00ff"
  - name: caudate-right
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [72], grow_mm: -1.0}
    group: striatum-right
    detail: true  # printed on the striatum's papermesh in C
    ink: C
    colour: "#c000ff"
  - name: putamen-right
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [74], grow_mm: -1.0}
    group: striatum-right
    detail: true  # printed on the striatum's papermesh in M
    ink: M
    colour: "#c000ff"
  # The hippocampi are eroded by 2 mm: the tail curls up under the pulvinar, 1.3 mm from the thalamus.
  - name: hippocampus-left
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [37], grow_mm: -2.0}
    colour: "#ffd700"
  - name: hippocampus-right
    source: {volume: "deb:mricron-data/templates/aal.nii.gz", labels: [38], grow_mm: -2.0}
    colour: "#ffd700"
groups:
  thalamus: {faces: 40}
  striatum-left: {faces: 30}
  striatum-right: {faces: 30}
  hippocampus-left: {faces: 30}
  hippocampus-right: {faces: 30}
