"""Stored statistics do not depend on the Python version (issue 21, Medium 0).

Python 3.12 made ``sum()`` of floats compensated, so a plain ``sum`` gives 0.9999999999999999 for ten
0.1s on 3.11 and 1.0 on 3.12+; the run baseline then differed in the last digit of a mean.  Every
stored float sum is ``math.fsum`` (exactly rounded, the same everywhere).
"""

from __future__ import annotations

from autorobotist.design.body import Body
from autorobotist.run.observers import generation_stats
from autorobotist.search.base import Candidate, Evaluated
from autorobotist.skills.records import skill_weight

TENTHS = [0.1] * 10  # sum() on 3.11: 0.9999999999999999; fsum (and sum on 3.12+): 1.0


def test_generation_mean_is_exactly_rounded() -> None:
    body = Body([[3, 3], [3, 3]])
    evaluated = [Evaluated(Candidate(body), f, None, i) for i, f in enumerate(TENTHS)]
    assert generation_stats(evaluated)["mean"] == 0.1


def test_skill_weight_is_exactly_rounded() -> None:
    gains = [0.4, 0.1, 0.89, 0.4, 0.7, 0.7, 0.6]  # exact sum 3.79; a plain sum() on 3.11 ends ...224
    assert skill_weight(gains, delta_max=1.0) == (1.0 + 3.79) / 9.0 == 0.5322222222222223
