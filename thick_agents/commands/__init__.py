"""The ``thick`` commands, one module each: ``register(sub)`` adds the command's parser (its
options, with the shared ones from ``common``) and sets ``run``. A new command is a module
here plus one entry in ``COMMANDS``; ``cli.py`` only dispatches."""
from __future__ import annotations

from thick_agents.commands import (bench, collect, compare, config, demo, enjoy, evaluate, sweep, train,
                                   train_world_model, viz)

# Order = the order of ``thick --help``.
COMMANDS = (demo, train, compare, sweep, collect, evaluate, enjoy, train_world_model, viz, config, bench)
