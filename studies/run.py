"""The studies' one entry point: ``python studies/run.py NAME [ARGS...]``.

Every study is a sub-command that runs its script with the rest of the command line
(``python studies/run.py NAME --help`` shows that script's own options); the measurements go to the data
rows under ``studies/data`` (one JSON line each) or, for the studies without rows, to their section of the
page.  ``report`` writes the studies' page, ``studies/RESULTS.md``, from the rows (``--keep-slow`` takes the
fidelity panel's section, minutes to render, as it stands).  The entry point and the page generator are the
benchmarks' (``bench/_pages.py``); studies/README.md says what each study measures.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for _folder in (HERE.parent / "bench", HERE):  # bench/: the shared helpers; studies/ first
    if str(_folder) not in sys.path:
        sys.path.insert(0, str(_folder))

import _pages  # noqa: E402  (bench/_pages.py)

STUDIES: dict[str, tuple[str, str]] = {
    "fidelity": ("fidelity.py", "the fidelity panel: what cheaper protocols keep of the paper fitness"),
    "rung-screen": ("rung_screen.py", "rung screening from the fidelity panel's curves (offline)"),
    "e1-ppo": ("e1_ppo.py", "EvoGym 1.0's own PPO code beside the paper protocol"),
    "lr-schedule": ("lr_schedule.py", "the paper and paper-decay learning-rate schedules side by side"),
    "rung-generation": ("rung_generation.py", "one real generation under the rung screen and under paper"),
    "agent-fidelity": ("agent_fidelity.py", "the parse corpus and Eq. 2 updates"),
    "evidence": ("evidence.py", "the library's evidence under a scripted model on a loopback endpoint"),
    "ablations": ("ablations.py", "the A1-A4 ablations of ablations-pusher at an affordable setting"),
}
"""Sub-command name: (script in studies/, what it measures)."""

ENTRY = _pages.Entry(page=_pages.STUDIES, heading="studies", doc=__doc__, scripts=STUDIES, commands={
    "report": (_pages.STUDIES.main, "write studies/RESULTS.md from studies/data (--check: only compare; "
                                    "--keep-slow: the fidelity panel's section as it stands)"),
})
main = ENTRY.main


if __name__ == "__main__":
    sys.exit(main())
