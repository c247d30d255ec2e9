"""Every MJCF name the Python code uses, in one place (``models/parafoil/*.xml``)."""

from ..resources import MODELS

#: folder holding the MJCF files (``resources``: the checkout's ``models/`` or the wheel's copy)
MODEL_DIR = MODELS / "parafoil"
#: the parafoil alone, and the scene (parafoil over a ground plane) that includes it
PARAFOIL_XML = MODEL_DIR / "parafoil.xml"
SCENE_XML = MODEL_DIR / "scene.xml"

# bodies
CANOPY = "canopy"
PAYLOAD = "payload"
# joints
ROOT_JOINT = "root"          # free joint of the canopy; its origin is the confluence point C
CONFLUENCE_JOINT = "confluence"  # ball joint of the payload at C
# sites
CONFLUENCE_SITE = "confluence"
CANOPY_AC_SITE = "canopy_ac"
PAYLOAD_CM_SITE = "payload_cm"
# geoms
CANOPY_GEOM = "canopy"
PAYLOAD_GEOM = "payload"
GROUND_GEOM = "ground"
# actuators (brakes)
BRAKE_LEFT = "brake_left"
BRAKE_RIGHT = "brake_right"
# keyframes
TRIM_KEY = "trim"

# added by the landing task's scene (alhat_mj.task.scene) to the flight model's MJCF
AGENT_CAMERA = "agent"        # the down-looking camera of eq. 16
HAZARD_PREFIX = "hazard_"     # hazard ellipse geoms hazard_000, hazard_001, ...
HAZARD_GROUP = 0              # geom group of the hazards: drawn by default (viewer, renders)
