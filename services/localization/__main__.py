from common.runtime import main_for
from services.localization.node import SPEC

main_for(SPEC)
