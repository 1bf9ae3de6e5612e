"""Photo plans: the arm angles a sphere rig photographs, chosen with the corpus and the methods.

A sphere rig's cost is photos: one arm angle measures a whole θh × φd slice at θd ≈ half the
phase angle, limited near the specular peak by the camera's pixel footprint and near grazing by
the binning's cosine limit. This package turns a rig's geometry and a corpus into ``photos-K``
plans (:mod:`core.planning.photo_plan`, the file; :mod:`core.planning.select`, the choice by
leave-one-material-out error), and samples a known BRDF the way such a plan measures it
(:mod:`core.planning.ideal`). It stands on acquisition (the rig's coverage), reconstruction (the
method a plan is chosen for) and materials; nothing else in core imports it.
"""
