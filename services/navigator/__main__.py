from common.runtime import main_for
from services.navigator.node import SPEC

main_for(SPEC)
