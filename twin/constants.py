"""Names, dimensions and limits of the Manway testbed twin.

Every number has its unit in its name or comment; facts come from
``../shared/spec/testbed.md`` (the Doosan M1013 DH table, limits and masses, the D435i
and VGC10 data sheets); dimensions the paper does not give are engineering choices made
here and recorded once. Frames: ``W`` is the world (floor at z = 0); ``C`` is the
compartment frame, origin on the floor below the man-way centre at the outer face of the
front wall, +x pointing into the compartment, +z up. Poses are metres + quaternion wxyz.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ASSETS_DIR = Path(__file__).resolve().parent / "assets"
SCENE_XML = ASSETS_DIR / "scene.xml"
COMPARTMENT_XML = ASSETS_DIR / "compartment.xml"

# --- simulation ------------------------------------------------------------------------
TIMESTEP_S = 0.002
CONTROL_HZ = 500.0  # the arm servo runs every physics step

# --- Doosan M1013, modified DH (Craig): (alpha_{i-1} [rad], a_{i-1} [m], d_i [m], offset [rad])
DH_TABLE = np.array(
    [
        [0.0, 0.0, 0.1525, 0.0],
        [-np.pi / 2, 0.0, 0.0345, -np.pi / 2],
        [0.0, 0.620, 0.0, np.pi / 2],
        [np.pi / 2, 0.0, 0.559, 0.0],
        [-np.pi / 2, 0.0, 0.0, 0.0],
        [np.pi / 2, 0.0, 0.121, 0.0],
    ]
)
ARM_JOINTS = tuple(f"joint_{i}" for i in range(1, 7))
ARM_LINKS = tuple(f"link_{i}" for i in range(1, 7))
ARM_ACTUATORS = tuple(f"servo_{i}" for i in range(1, 7))
JOINT_LIMITS_RAD = np.deg2rad(
    np.array([[-360, 360], [-360, 360], [-160, 160], [-360, 360], [-360, 360], [-360, 360]], float)
)
VELOCITY_LIMITS_RAD_S = np.deg2rad(np.array([120, 120, 180, 225, 225, 225], float))
# arm speeds are fractions of the velocity limits in [MIN_SPEED_FRACTION, 1] (slower is no
# "careful" move but a request for ~1/speed path samples), and a joint move lasts at most
# MAX_JOINT_MOVE_S [s]
MIN_SPEED_FRACTION = 0.01
MAX_JOINT_MOVE_S = 120.0
TORQUE_LIMITS_NM = np.array([346, 346, 163, 50, 50, 50], float)
LINK_MASSES_KG = {"link_0": 4.12, "link_1": 7.8, "link_2": 10.83, "link_3": 3.68,
                  "link_4": 3.82, "link_5": 2.82, "link_6": 1.16}
PAYLOAD_KG = 10.0
# Servo gains of the joint position controller (PD + integral, gravity compensated).
SERVO_KP_NM_RAD = np.array([24000, 24000, 12000, 3000, 3000, 1500], float)
SERVO_KD_NMS_RAD = np.array([900, 900, 450, 80, 80, 40], float)
SERVO_KI_NM_RAD_S = np.array([60000, 60000, 30000, 6000, 6000, 3000], float)
# Reflected rotor inertia of the harmonic drives [kg m^2] (engineering choice).
ARMATURE_KG_M2 = np.array([1.2, 1.2, 0.6, 0.15, 0.15, 0.15], float)

# --- mobile base (differential-drive AMR stand-in) -------------------------------------
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
BASE_ACTUATORS = ("drive_x", "drive_y", "drive_yaw")
BASE_FOOTPRINT_M = (0.80, 0.60)  # length (x) x width (y)
BASE_DECK_HEIGHT_M = 0.35
BASE_WHEEL_RADIUS_M = 0.10
BASE_TRACK_M = 0.50  # distance between the drive wheels
BASE_MAX_SPEED_M_S = 1.5
BASE_MAX_YAW_RATE_RAD_S = 1.5
BASE_MAX_ACCEL_M_S2 = 1.0
BASE_MAX_YAW_ACCEL_RAD_S2 = 2.0
ARM_MOUNT_M = (0.20, 0.0, 0.75)  # arm base frame in the base frame: pedestal at the front

# --- OnRobot VGC10 + tool ---------------------------------------------------------------
GRIPPER_LENGTH_M = 0.090
CUP_LENGTH_M = 0.020
TCP_OFFSET_M = GRIPPER_LENGTH_M + CUP_LENGTH_M  # flange to the cup faces, along flange z
CUP_OFFSETS_M = ((0.03, 0.03), (-0.03, 0.03), (-0.03, -0.03), (0.03, -0.03))
CUP_RADIUS_M = 0.012
GRIPPER_MASS_KG = 0.8
SEAL_MAX_TILT_DEG = 8.0  # cups seal only when the face normal is within this of the tool axis
SEAL_MAX_GAP_M = 0.004  # ... and every cup touches or is within this of the face
VACUUM_MAX_KPA = 80.0

# --- RealSense D435i -------------------------------------------------------------------
# The image sizes and intrinsics are the MJCF's (robot.xml: each camera's resolution, focal
# length and sensor size), read from the model by twin.camera.resolution and intrinsics: the
# sizes the twin renders. The depth noise at a distance is twin.camera.stereo_sigma_m (9.5 mm,
# 0.47 %, at 2 m with the depth camera's focal length). The data sheet's figures, which the
# tests hold the model to:
COLOR_FOV_DEG = (69.0, 42.0)
DEPTH_FOV_DEG = (87.0, 58.0)
DEPTH_RMS_SPEC_FRACTION_AT_2M = 0.02  # "< 2 % at 2 m"
DEPTH_RANGE_M = (0.3, 3.0)
STEREO_BASELINE_M = 0.050
# The close-range mode (ATTACH's look at the seat): both streams at 480 x 270, the full
# stream's 16:9 (MuJoCo renders the sensor's frustum into whatever viewport it is given: at
# 424 x 240, 0.6 % off that aspect, a plane 25 deg oblique came back tilted 0.22 deg). The
# minimum depth of a D4xx scales with the image width (its stereo matcher searches a fixed
# number of disparity pixels): 0.3 m x 480 / 1280 = 0.11 m; 0.12 m taken.
CLOSE_DEPTH_SIZE = (480, 270)
CLOSE_DEPTH_RANGE_M = (0.12, 1.5)

# --- compartment (C frame) --------------------------------------------------------------
MANWAY_DIAMETER_M = 0.45
MANWAY_CENTER_C = np.array([0.05, 0.0, 1.15])  # the paper's centroidal waypoint
WALL_THICKNESS_M = 0.10
CHAMBER_X_M = (0.10, 1.10)  # interior depth
CHAMBER_Y_M = (-0.80, 0.80)  # interior width
CHAMBER_HEIGHT_M = 1.80
FRONT_WALL_HALF_WIDTH_M = 0.90
FRONT_WALL_HEIGHT_M = 1.90
MANWAY_RING_SEGMENTS = 24
# The DOPE cuboid: the compartment's outer bounding box in C [m].
CUBOID_MIN_C = np.array([0.0, -0.90, 0.0])
CUBOID_MAX_C = np.array([1.20, 0.90, 1.90])
# Nozzle seat: a plate inclined 30 deg towards the man-way; its face centre and normal.
SEAT_TILT_DEG = 30.0
SEAT_FACE_CENTER_C = np.array([0.3975, 0.12, 0.7697])
SEAT_STANDOFF_M = 0.005  # dam face to seat face at the attach pose
SEAT_PLATE_HALF_M = (0.17, 0.14)  # the seat plate's face: half its long side (the seat's x) and short side [m]
# The seating tolerance: the seat locks the dam (twin.Twin.try_attach) and ATTACH releases it
# only within 3 mm / 1 deg of its attach pose. A nozzle dam seals on an elastomer ring
# compressed against the nozzle's machined face: a segment that sits 3 mm off its locating
# ring still engages its locking pins and keeps the seal's contact band on the face; 1 deg
# over the segment's 0.25 m length opens a ~4 mm wedge at its far edge, about what the ring
# takes up. (10 mm / 3 deg, the tolerance before, "locked" a segment that does not seal.)
ATTACH_TOL_M = 0.003
ATTACH_TOL_DEG = 1.0
# What a perceived compartment pose may be off by before a plan on it is wrong (campaigns,
# perception benches): the tolerance the attach had before; the seat itself is above.
PERCEPTION_TOL_M, PERCEPTION_TOL_DEG = 0.010, 3.0
# Dam segment and its stand (beside the robot's working position).
DAM_SIZE_M = (0.25, 0.18, 0.03)
DAM_MASS_KG = 2.5
STAND_CENTER_C = np.array([-0.45, -0.80])
STAND_SIZE_M = (0.30, 0.24, 0.55)

# --- scenario randomisation (world frame) ----------------------------------------------
COMPARTMENT_NOMINAL_W = (2.6, 0.0, 0.0)  # x [m], y [m], yaw [rad]
COMPARTMENT_JITTER = (0.25, 0.25, np.deg2rad(10.0))
ROBOT_START_NOMINAL_W = (-0.7, 0.0, 0.0)
# the site's floor in front of the steam generator, in C: (x_min, x_max), (y_min, y_max) [m].
# Navigation goals outside it are refused; it holds every randomised start (x_c about -3.9 to
# -2.7 m, |y_c| < 1.3 m) with room to spare, and the compartment itself (x_c 0 to 1.2 m)
SITE_FLOOR_C_M = ((-5.0, 1.5), (-3.0, 3.0))
ROBOT_START_JITTER = (0.30, 0.40, np.deg2rad(15.0))

# --- names in the MJCF -----------------------------------------------------------------
SITE_TCP = "tcp"
SITE_WAYPOINT = "waypoint"
SITE_TARGET = "target"
SITE_SEAT = "seat"
SITE_DAM_GRIP = "dam_grip"
CAMERA_COLOR = "d435_color"
CAMERA_DEPTH = "d435_depth"
CAMERA_OVERVIEW = "overview"
BODY_BASE = "base"
BODY_GRIPPER = "gripper"
BODY_COMPARTMENT = "compartment"
BODY_DAM = "dam"
BODY_SEAT = "nozzle_seat"
JOINT_DAM = "dam_free"
EQ_SUCTION = "suction"
EQ_SEAT_LOCK = "seat_lock"
KEYFRAMES = ("home", "stow", "perceive", "camera_check")
