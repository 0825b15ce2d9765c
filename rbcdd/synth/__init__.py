"""Scenes and the RGB-D sensor model: a simulated Kinect looking at walls, doors and niches.

The simulator builds a room as a triangle mesh (:func:`build_scene`), casts one ray per pixel
into it with Open3D's ``RaycastingScene`` (:class:`Renderer`), and turns the exact depth into
what a first-generation Kinect would report (:class:`NoiseModel`):

* axial noise with the standard deviation measured by Nguyen, Izadi and Lovell (2012),
  "Modeling Kinect sensor noise for improved 3D reconstruction and tracking", 3DIMPVT:
  ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` metres, plus their incidence term beyond 60°;
* disparity quantization as analysed by Khoshelham and Oude Elberink (2012), "Accuracy and
  resolution of Kinect depth data for indoor mapping applications", Sensors 12(2): depth is
  ``f b / d`` for a disparity ``d`` measured in steps of ``q`` pixels, so the reported depths
  are the levels ``z_k = f b / (k q)`` and neighbouring levels are ``z^2 q / (f b)`` apart
  (about 7 cm at 5 m with ``f = 580 px``, ``b = 0.075 m``, ``q = 1/8 px``);
* no return outside the working range, at grazing incidence, where the IR projector (beside
  the camera) cannot light the surface (the shadows along depth edges of every structured-light
  sensor), at sparse random pixels and in a few small clustered holes.

Nothing here is shaped to help a detector: doors, walls and furniture are sampled from ranges
typical of buildings, and the sensor sees them as they are.

Frames
------
The *wall frame* (world) has x along the wall normal, pointing from the robot's side into the
wall; the wall face the robot sees is the plane x = 0; y runs along the wall (left as seen by a
robot looking along +x); z is up with the floor at z = 0. The door opening is centred at y = 0.
Robot positions are placed around the door centre on the wall-face line, (0, 0): for distance
``d`` and angle ``a`` (degrees from the wall line, 90 = straight in front) the sensor is at
``d (-sin a, cos a)``.

The sensor *body* frame is x forward (the optical axis), y left, z up
(``docs/conventions.md``). A body point maps to the world as
``p_w = R_z(psi) R_y(pitch) R_x(roll) p_b + t``, so with a level sensor the detector's
alignment ``R_z(psi) p_b`` makes the walls parallel to the y-z plane.
Pixel (row, col): col increasing is body -y, row increasing is body -z.

The package has one module per part: :mod:`rbcdd.synth.scene` (the mesh),
:mod:`rbcdd.synth.sensor` (camera, pose, ray casting, noise) and
:mod:`rbcdd.synth.protocol` (the paper's grid of positions and the samples on it); their public
names are re-exported here.
"""

from __future__ import annotations

from rbcdd.regions import BANDS, REGIONS, band_of, region_of
from rbcdd.synth.protocol import (
    NICHE_SIZES,
    PITCH_LIMIT_DEG,
    FieldOptions,
    GridPosition,
    Sample,
    field_positions,
    format_table1,
    heading_range_deg,
    leaf_seen_height,
    leaf_seen_width,
    make_sample,
    protocol_positions,
    protocol_samples,
    random_scene,
    robot_xy,
    sample_sidecar,
    simulate,
    table1,
    write_protocol,
)
from rbcdd.synth.scene import (
    DOOR_STATES,
    LEAF_GAP_BOTTOM_M,
    LEAF_GAP_SIDE_M,
    LEAF_GAP_TOP_M,
    STATES,
    Furniture,
    SceneSpec,
    Surface,
    build_scene,
    check_range,
    rot_z,
)
from rbcdd.synth.sensor import (
    NOISE_KINDS,
    Camera,
    NoiseModel,
    RayHits,
    Renderer,
    SensorPose,
    kinect_axial_sigma,
    quantize_depth,
    ray_directions_body,
    render,
)

__all__ = [
    "BANDS",
    "DOOR_STATES",
    "LEAF_GAP_BOTTOM_M",
    "LEAF_GAP_SIDE_M",
    "LEAF_GAP_TOP_M",
    "NICHE_SIZES",
    "NOISE_KINDS",
    "PITCH_LIMIT_DEG",
    "REGIONS",
    "STATES",
    "Camera",
    "FieldOptions",
    "Furniture",
    "GridPosition",
    "NoiseModel",
    "RayHits",
    "Renderer",
    "Sample",
    "SceneSpec",
    "SensorPose",
    "Surface",
    "band_of",
    "build_scene",
    "check_range",
    "field_positions",
    "format_table1",
    "heading_range_deg",
    "kinect_axial_sigma",
    "leaf_seen_height",
    "leaf_seen_width",
    "make_sample",
    "protocol_positions",
    "protocol_samples",
    "quantize_depth",
    "random_scene",
    "ray_directions_body",
    "region_of",
    "render",
    "robot_xy",
    "rot_z",
    "sample_sidecar",
    "simulate",
    "table1",
    "write_protocol",
]
