"""Published results a plant's row in the plants grid is read against, shared by the plants they cover."""

from treegen.plants.base import Anchor

ITER_URL = "https://www.mdpi.com/1999-4893/16/6/282"
ITER_CLASSIC = Anchor("ITER", "solved with a shallow oblique tree (every classic-control task)",
                      f"Engelhardt et al., Algorithms 16(6):282, 2023, {ITER_URL}")
ICCT_NUMBER = ("parity with deep RL on six domains with 300-600x fewer parameters (no per-domain return found in the "
               "abstract)")
