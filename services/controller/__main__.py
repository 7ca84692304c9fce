from common.runtime import main_for
from services.controller.node import SPEC

main_for(SPEC)
