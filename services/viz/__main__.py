from common.runtime import main_for
from services.viz import SPEC

main_for(SPEC)
