from common.runtime import main_for
from services.planner.node import SPEC

main_for(SPEC)
