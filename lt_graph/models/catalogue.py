"""The alignment parameters a scene's ``[trackers.alignment]`` table may set, per tracker model.

Names as in files (unit suffix included) and what each one is: ``leica-mirror`` (Ulrich
eq. 28, the NIST form of Loser & Kyle's geometric model, :mod:`.leica_mirror`) and
``gimbal-mirror`` (Zhuang et al. section 2 and Table 2, :mod:`.gimbal_mirror`).  Pure data:
the model modules and :mod:`.instruments` both read it, so it imports neither.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Parameter:
    name: str  # as in files, with its unit suffix
    meaning: str


LEICA_MIRROR = (
    Parameter("beam_offset_n_m", "x1n: beam offset normal to the transit axis"),
    Parameter("beam_offset_z_m", "x1z: beam offset along the zenith direction"),
    Parameter("transit_offset_m", "x2: offset between the transit (vertical) and standing axes"),
    Parameter("mirror_offset_m", "x3: sideways shift of the reflected beam by the mirror offset (sqrt 2 x the offset along the normal)"),
    Parameter("vertical_index_offset_rad", "x4: zero of the vertical (zenith) encoder"),
    Parameter("beam_tilt_n_rad", "x5n: beam tilt normal to the transit axis (with x9n)"),
    Parameter("beam_tilt_z_rad", "x5z: beam tilt in the zenith direction (with x7 and x9z)"),
    Parameter("mirror_tilt_rad", "x6: mirror tilt: the mirror-to-transit-axis angle off 45 deg (tilt about the in-plane axis normal to the transit axis)"),
    Parameter("transit_tilt_rad", "x7: transit-axis tilt (non-orthogonality to the standing axis)"),
    Parameter("horizontal_eccentricity_x_rad", "x8x: horizontal-encoder eccentricity, x component"),
    Parameter("horizontal_eccentricity_y_rad", "x8y: horizontal-encoder eccentricity, y component"),
    Parameter("vertical_eccentricity_n_rad", "x9n: vertical-encoder eccentricity, normal component"),
    Parameter("vertical_eccentricity_z_rad", "x9z: vertical-encoder eccentricity, zenith component"),
    Parameter("range_zero_offset_m", "x10: zero offset of the distance meter"),
    Parameter("horizontal_scale_cos2_rad", "x11a: second-order horizontal-encoder error, cos 2H term"),
    Parameter("horizontal_scale_sin2_rad", "x11b: second-order horizontal-encoder error, sin 2H term"),
    Parameter("vertical_scale_cos2_rad", "x12a: second-order vertical-encoder error, cos 2V term"),
    Parameter("vertical_scale_sin2_rad", "x12b: second-order vertical-encoder error, sin 2V term"),
)

GIMBAL_MIRROR = (
    Parameter("beam_azimuth_rad", "direction of the incoming beam b_I: azimuth in the tracker frame (absolute; 0 with zenith 0 is +z)"),
    Parameter("beam_zenith_rad", "direction of the incoming beam b_I: zenith in the tracker frame"),
    Parameter("mirror_center_x_m", "c_x: mirror-centre offset: the incoming beam's miss distance from the nominal mirror centre, across the beam (x)"),
    Parameter("mirror_center_y_m", "c_y: mirror-centre offset: the incoming beam's miss distance from the nominal mirror centre, across the beam (y)"),
    Parameter("axis_offset_a1_m", "a1: common-normal offset between the two gimbal axes"),
    Parameter("axis_offset_e2_m", "e2: offset of the mirror surface from the second axis, along the mirror normal"),
    Parameter("axis_twist_alpha1_rad", "alpha1: twist between the two gimbal axes, deviation from the nominal 90 deg"),
    Parameter("joint_offset_theta2_rad", "dtheta2: zero offset of the second joint, deviation from the nominal 90 deg"),
    Parameter("mirror_twist_alpha2_rad", "alpha2: twist of the mirror normal about the second axis, deviation from the nominal 90 deg"),
)
