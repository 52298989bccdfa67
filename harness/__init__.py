"""rbd-harness: a readable rigid-body-dynamics reference run side by side with real engines.

Layers, each importing only from the layers before it (``tests/test_layers.py`` walks the imports):

0. ``errors``, ``urdf_prep``, ``timing``: helpers every layer may use, adapters included;
1. ``engines``: one adapter per engine, the only code that imports an engine package;
2. ``quantities``, ``sampling``, ``results``: what is compared and how its error is measured; the
   sampled states; one task's result, which writes and reads its own files; ``envs``: one environment
   per pinned engine version (``mujoco==4.1.0``), whose interpreter runs that version's workers;
3. ``diagnosis``, ``worker``, ``executor``, ``runner``, ``verdicts``: tasks in worker processes, the
   comparison of their results, the findings that explain a difference, the per-engine verdicts;
4. ``identities``, ``simulate``, ``loops``: the experiments, returning data;
5. ``report``: every output file (CSV, JSON, markdown, figures, HTML) from that data; ``diff``: what
   changed between two reports;
6. ``cli``: every subcommand and its options; ``testing``: the pytest plugin.
"""

# module (the first part of its name under harness) -> layer; the import-direction test reads it
LAYERS = {"errors": 0, "urdf_prep": 0, "timing": 0, "memory": 0, "engines": 1, "quantities": 2, "sampling": 2, "results": 2,
          "envs": 2, "diagnosis": 3, "verdicts": 3, "worker": 3, "executor": 3, "runner": 3, "identities": 4,
          "simulate": 4, "loops": 4, "report": 5, "diff": 5, "cli": 6, "testing": 6}
