"""Defaults of other packages that `--help` texts quote, repeated here so that building the parser imports none of
them (numpy, scipy, cflib); tests/cli/test_cli_fuzz.py checks that every copy agrees with its source."""

from __future__ import annotations

#: sim.localisation.PRESETS and DEFAULT_LOCALISATION: the simulated positioning systems.
SIM_LOCALISATIONS = ("mocap", "lighthouse", "lps-twr", "lps-tdoa", "external")
SIM_LOCALISATION = "lps-twr"
#: core.errorbudget.DEFAULT_POSITIONING: the positioning system of a scene whose `localisation:` names none.
POSITIONING = "mocap"
#: sim.server.DEFAULT_BASE_PORT: UDP port of simulated drone 0.
SIM_BASE_PORT = 19850
#: compiler.pipeline.DEFAULT_TUBE: tube radius around scheduled segments without a scene, m.
COMPILE_TUBE = 0.1
#: analysis.runs.DEFAULT_UNCERTAINTY: how far a logged estimate may be from the truth, for runs without truth, m.
EVAL_UNCERTAINTY = 0.05
#: core.model.MAX_MARGIN: the largest margin a plan or a flight may ask for, m.
MAX_MARGIN = 10.0
