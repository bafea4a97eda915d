"""The ``scapecap`` command line: a thin click group; each stage lives in ``scapecap/<stage>/cli.py``.

Errors of kind :class:`~scapecap.errors.InputError` print one line ``error: ...`` and exit 2.
"""

from __future__ import annotations

import importlib
import sys

import click

from scapecap import __version__
from scapecap.errors import InputError

#: (module, attribute) of each subcommand, in the order of the pipeline.
COMMANDS = [
    ("scapecap.body.cli", "command"),
    ("scapecap.calib.cli", "command"),
    ("scapecap.calib.cli", "convert_command"),
    ("scapecap.synth.cli", "command"),
    ("scapecap.background.cli", "command"),
    ("scapecap.track.cli", "command"),
    ("scapecap.fit.cli", "command"),
    ("scapecap.measure.cli", "command"),
    ("scapecap.io.export_cli", "command"),
]


class Group(click.Group):
    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except InputError as e:
            click.echo(f"error: {e}", err=True)
            ctx.exit(2)


@click.group(cls=Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="scapecap")
def main():
    """scapecap: detailed 3D body shape and pose from 3-4 calibrated camera views.

    Typical pipeline on a take folder: calibrate, subtract-background, track-cylinders, fit,
    measure, export. Run `scapecap COMMAND --help` for each.
    """


for _module, _attr in COMMANDS:
    main.add_command(getattr(importlib.import_module(_module), _attr))

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
