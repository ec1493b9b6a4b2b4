# CT head: skin > skull > intracranial space, from the sample project that Debian's invesalius-examples ships
# (an InVesalius 3 .inv3 archive: int16 Hounsfield units on a 108 x 256 x 256 grid, 0.957 x 0.957 x 1.5 mm).
# tasks/input/invesalius.py reads it into RAS millimetres with the grid centre at (0, 0, 0). Surfaces are extracted at
# build time; nothing is committed. Each `inside` below repeats an outer structure's selection, so every surface
# stays >= 5 mm inside its parent (measured: skin-skull 5.1 mm min / 9.2 median, skull-intracranial 7.8 / 8.7).
# The 150-face papermeshes cut corners by up to ~7 mm, so at 100 mm print size (1 mm = 2.2 mm of the model) the
# fit step needs those gaps (it failed with 3.5 mm skin-skull, 2.9 mm skull-intracranial), and the level cut
# needs room for its cap between skull and intracranial (with 4.8 mm min / 5.9 median: "section too narrow").
name: ct-head
title: "CT head: skin, skull and intracranial space"
provenance: >-
  Debian package invesalius-examples 3.1.99998-4 (/usr/share/doc/invesalius-examples/examples/Cranium.inv3):
  the "ProMED CT 0051" head CT (modality CT, 108 axial slices of 256 x 256, 0.957 x 0.957 x 1.5 mm, teeth to
  vertex) shipped as the sample project of InVesalius 3 (CTI Renato Archer, Brazil). The image is read from the
  archive's matrix.dat with the shape, dtype and spacing of its main.plist; the masks and surfaces it also holds
  are not used.
licence: >-
  GPL-2 (debian/copyright of the invesalius source package: Files * and debian/*, (c) 2008-2021 Centro de
  Tecnologia da Informacao Renato Archer and the InVesalius authors); the project metadata name no patient.
  Derived meshes inherit the GPL-2 terms.
options:
  faces: 150
  size_mm: 100  # at 150 the skin's top piece unfolds to 548 x 237 mm (A3 fits it up to 114 mm)
  paper: A3
  clearance_mm: 1.0
  seed: 0
structures:
  # Air is about -1000 HU, fat about -100: -300 keeps skin and fat. The 2 mm opening drops the thin head rest
  # behind the head; per-slice filling closes the airways and sinuses; the 8 mm closing removes the last
  # handles (genus 2 without it). Flat caps where the scan ends (at the upper teeth, at the vertex).
  - name: skin
    source: {volume: "deb:invesalius-examples/Cranium.inv3", above: -300, opening_mm: 2, fill: slices,
             closing_mm: 8}
    colour: "#e8c3a0"
  # Bone (> 250 HU) 4 mm inside the skin, each slice's enclosed cavity filled, then an 18 mm closing: genus 5
  # with 6 mm, 1 with 10 mm, 0 from 14 mm, but at 14 mm the jaw and palate leave a notch that the 150-face
  # papermesh folds flat (its cavity then self-intersects in the cut step). A smoothed skull envelope: the
  # orbits, the nasal aperture and the temporal fossae are bridged; cut flat near the bottom of the scan. The
  # closing also bridges the bone's notch at the root of the nose, where the skin is concave too (1.8 mm apart):
  # the surface is moved 3 mm inward.
  - name: skull
    source:
      volume: "deb:invesalius-examples/Cranium.inv3"
      above: 250
      fill: slices
      closing_mm: 18
      max_closing_mm: 20
      inside: {above: -300, opening_mm: 2, fill: slices, closing_mm: 8}
      inside_margin_mm: 4
      grow_mm: -3
    colour: "#efe6cf"
  # Printed onto the skin (step g): the bone itself, closed only as far as genus 0 needs (14 mm, where the skull
  # level takes 18 mm and moves it 3 mm inward), cyan where it lies closest under the skin (forehead, cheekbones,
  # jaw, the back of the head) and fading to white where the soft tissue is 6 mm thick at print scale (14 mm of
  # the head). Clipping, not inflation: inflation's ramp runs to the farthest hit (50 mm, through the face), which
  # left every pixel within 3 mm of the bone nearly full cyan. The lining of the skull's cavity lies inside the
  # bone and shows it at full ink.
  - name: bone
    source:
      volume: "deb:invesalius-examples/Cranium.inv3"
      above: 250
      fill: slices
      closing_mm: 14
      max_closing_mm: 20
      inside: {above: -300, opening_mm: 2, fill: slices, closing_mm: 8}
      inside_margin_mm: 4
    group: skin
    role: texture
    ink: C
    mode: clipping
    near_mm: 0
    far_mm: 6
  # Brain and CSF (-20..90 HU) 12 mm inside the skull envelope closed by 14 mm (which lies inside the 18 mm
  # one; with the 18 mm envelope, soft tissue of the orbits and temporal fossae joins in and leaves handles),
  # so it is 1.2 L where the whole intracranial space is about 1.4 L: the margin leaves room for the cut's cap.
  # The 3 mm opening cuts the last links to that tissue, the component at the grid centre (0, 0, 0) is the
  # intracranial space (cut flat in the posterior fossa where the scan ends), filled and closed by 3 mm.
  - name: intracranial
    source:
      volume: "deb:invesalius-examples/Cranium.inv3"
      above: -20
      below: 90
      opening_mm: 3
      component_at_mm: [0.0, 0.0, 0.0]
      fill: 3d
      closing_mm: 3
      inside:
        above: 250
        fill: slices
        closing_mm: 14
        max_closing_mm: 20
        inside: {above: -300, opening_mm: 2, fill: slices, closing_mm: 8}
        inside_margin_mm: 4
      inside_margin_mm: 12
    colour: "#d9a0a0"
