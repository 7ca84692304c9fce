from common.runtime import main_for
from services.ros2 import SPEC

main_for(SPEC)
