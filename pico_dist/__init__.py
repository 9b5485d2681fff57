"""pico_dist: training, ablation and export platform for PICO (6DoF surgical-instrument pose).

One way data flows: files → data → model → losses/metrics → train loop → tracking, and no module reaches backwards.
The packages (and the top-level modules) are layered, lowest first:

1. foundation: `arguments`, `choices`, `constants`, `errors`, `io`, `geometry`;
2. data: `data` (reads data sets), `synth` (writes them);
3. model: `models`, `detect`;
4. losses/metrics: `losses`, `metrics`, `reports`;
5. runtime: `infer` (reads what `export` wrote);
6. tracking: `tracking`, where the records flow; it imports the foundation only, and its producers import it;
7. train loop: `train`;
8. export: `export`;
9. sweep: `sweep`;
10. entry points: `cli`, ``__main__`` (thin).

A module imports only lower layers, or its own layer's packages that its package's docstring names: each package's
docstring says its layer and which pico_dist packages it may import, and ``tests/test_import_layers.py`` checks every
import (those inside functions too) against one table.
"""

__version__ = "0.1.0"
