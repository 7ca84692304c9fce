from common.runtime import main_for
from services.viz.node import SPEC

main_for(SPEC)
