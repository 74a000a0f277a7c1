"""Builders of test and sample inputs: exact meshes of sheet-metal parts, synthetic scans.

Not part of the pipeline: the tests, ``tools/make_samples.py`` and
``tools/scan_agreement.py`` use them.

* :mod:`~o3dgrasp.testing.meshes`: outlines, extrusion, revolution, boxes, rigid transforms;
* :mod:`~o3dgrasp.testing.parts`: the sample parts (``samples/parts/*.stl``) and their
  default dimensions;
* :mod:`~o3dgrasp.testing.shapes`: both in one namespace, for tests
  (``from o3dgrasp.testing import shapes``);
* :mod:`~o3dgrasp.testing.scans`: synthetic one-sided scans of a mesh, and how a scan's
  grasps agree with the CAD part's;
* :mod:`~o3dgrasp.testing.bins`: synthetic filled bins (sample parts dropped into a box,
  scanned from above) for ``o3dgrasp pick``;
* :mod:`~o3dgrasp.testing.sheet_bins`: bins of sheet-metal parts in layers with known
  poses, a pinhole scan, visible fractions and ``TRUTH.json``, for ``o3dgrasp locate``;
* :mod:`~o3dgrasp.testing.locating_score`: a located pose's error (surface to surface)
  and the matching of reported instances to the true ones (recall, precision).

Extruding a polygon (every part with a hole or a bent profile) triangulates its caps with
mapbox-earcut, which only the ``testing`` extra installs
(``pip install 'o3dgrasp[testing]'``).  It is imported when a polygon is extruded, so every
module here imports without it, and a builder that needs it says how to install it.
"""
