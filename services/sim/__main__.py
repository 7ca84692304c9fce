from common.runtime import main_for
from services.sim.node import SPEC

main_for(SPEC)
