"""Shapes from images: space carving and the depth-corrected prediction.

Below both :mod:`activehof.model` (its evaluation reconstructs with depth) and
:mod:`activehof.planning` (Active-HOF with depth plans on the corrected shape).
"""
