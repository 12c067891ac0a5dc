"""Pixels and IMU readings to measurements (bearings, ranges, relative rotations, tracked IDs). OpenCV and filterpy; no I/O. May import control.

Camera frame everywhere: x right, y down, z forward (OpenCV); the body camera looks along body +x (control/camera_model.py).
"""

from control.camera_model import MUJOCO_TO_CV, ROTATION_BODY_CAMERA, CameraMount, Intrinsics
from perception.levelling import (camera_to_body, level_bearings, levelling_rotation, planar_angle_rad,
                                  relative_yaw_from_mutual_bearings, roll_pitch_from_rotation)
from perception.ellipse_fit import ransac_ellipse, ransac_iterations
from perception.marker_detection import DetectionParams, MarkerDetection, MarkerDetector, MarkerIdentity, detect_markers
from perception.sphere_cone import range_from_solid_angle_m, refine_sphere_cones, sphere_cone_from_conic
from perception.range_filter import RangeFilterParams, RangeKalman
from perception.relative_pose import RelativePose, RelativePoseParams, relative_pose_from_views, rotation_angle_deg
from perception.steering import SteeringParams, centre_steering_yaw_rate, lost_contact_halt, saturate_yaw_rate
from perception.tracking import IouTracker, Track, TrackerParams, box_iou
from perception.vision_pipeline import (VisionMeasurement, VisionPipeline, VisionReading, to_measurement,
                                        vision_measurements)

__all__ = [
    "CameraMount", "DetectionParams", "Intrinsics", "IouTracker", "MUJOCO_TO_CV", "MarkerDetection", "MarkerDetector",
    "MarkerIdentity", "ROTATION_BODY_CAMERA", "RangeFilterParams", "RangeKalman", "RelativePose", "RelativePoseParams",
    "SteeringParams", "Track", "TrackerParams", "VisionMeasurement", "VisionPipeline", "VisionReading", "box_iou",
    "camera_to_body", "centre_steering_yaw_rate", "detect_markers", "level_bearings", "levelling_rotation",
    "lost_contact_halt", "planar_angle_rad", "ransac_ellipse", "ransac_iterations", "range_from_solid_angle_m", "refine_sphere_cones",
    "relative_pose_from_views", "relative_yaw_from_mutual_bearings", "roll_pitch_from_rotation", "rotation_angle_deg",
    "saturate_yaw_rate", "sphere_cone_from_conic", "to_measurement", "vision_measurements",
]
