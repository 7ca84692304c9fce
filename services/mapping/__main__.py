from common.runtime import main_for
from services.mapping.node import SPEC

main_for(SPEC)
