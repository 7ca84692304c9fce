import sys

from common.runtime import main_for
from services.localization.node import SPEC, join_pose_argument

sys.argv[1:] = join_pose_argument(sys.argv[1:])
main_for(SPEC)
