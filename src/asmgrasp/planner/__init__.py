"""Stage 6: the cascade planner (GQN -> GDN -> IQN) and its variants.

Importing the package registers the planner's own variants (:mod:`asmgrasp.planner.variants`)."""

from asmgrasp.planner import variants as variants  # the planner's own specs, registered
