from common.runtime import main_for
from services.ros2.node import SPEC

main_for(SPEC)
