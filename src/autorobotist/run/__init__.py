"""One run: its frozen configuration, the services it needs (LLM backend and recording, the store),
the table of searchers, the loop and its observers, transfer-source reading and the upsampling control.

``start_run`` / ``resume_run`` (:mod:`autorobotist.run.runner`) are the entry points.
"""
