"""The ``scapecap`` command line: a thin click group; each stage's command lives in its own module
(``scapecap/<stage>/cli.py``; ``export`` in ``scapecap/io/export_cli.py``), listed in ``COMMANDS``.

Errors of kind :class:`~scapecap.errors.InputError` print one line ``error: ...`` and exit 2;
warnings of kind :class:`~scapecap.errors.InputWarning` print one line ``warning: ...`` (once each).
"""

from __future__ import annotations

import importlib
import sys
import warnings

import click

from scapecap import __version__
from scapecap.errors import InputError, InputWarning

#: (name, module, attribute) of each subcommand, in the order of the pipeline. A stage's module
#: is imported only when its command runs (or for ``scapecap --help``), so that a command does
#: not pay for the imports of the others (scipy, trimesh, moderngl: a few tenths of a second).
COMMANDS = [
    ("learn", "scapecap.body.cli", "command"),
    ("calibrate", "scapecap.calib.cli", "command"),
    ("convert-calibration", "scapecap.calib.cli", "convert_command"),
    ("synth", "scapecap.synth.cli", "command"),
    ("subtract-background", "scapecap.background.cli", "command"),
    ("track-cylinders", "scapecap.track.cli", "command"),
    ("fit", "scapecap.fit.cli", "command"),
    ("measure", "scapecap.measure.cli", "command"),
    ("export", "scapecap.io.export_cli", "command"),
]


def _show_input_warning(message, category, filename, lineno, file=None, line=None):
    """Print an :class:`InputWarning` as one line ``warning: ...`` (others as Python does)."""
    if issubclass(category, InputWarning):
        click.echo(f"warning: {message}", err=True)
    else:
        _python_showwarning(message, category, filename, lineno, file, line)


_python_showwarning = warnings.showwarning


class Group(click.Group):
    def invoke(self, ctx):
        with warnings.catch_warnings():
            warnings.simplefilter("default", InputWarning)  # each message once
            warnings.showwarning = _show_input_warning
            try:
                return super().invoke(ctx)
            except InputError as e:
                click.echo(f"error: {e}", err=True)
                ctx.exit(2)


class LazyGroup(Group):
    """A :class:`Group` whose subcommands (``lazy``: name -> (module, attribute)) are imported on use."""

    def __init__(self, *args, lazy=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})

    def list_commands(self, ctx):
        return list(self.lazy) + [n for n in super().list_commands(ctx) if n not in self.lazy]

    def get_command(self, ctx, name):
        if name in self.lazy and name not in self.commands:
            module, attr = self.lazy[name]
            self.add_command(getattr(importlib.import_module(module), attr), name)
        return super().get_command(ctx, name)


@click.group(cls=LazyGroup, lazy={name: (module, attr) for name, module, attr in COMMANDS},
             context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="scapecap")
def main():
    """scapecap: detailed 3D body shape and pose from 3-4 calibrated camera views.

    Typical pipeline on a take folder: calibrate, subtract-background, track-cylinders, fit,
    measure, export. Run `scapecap COMMAND --help` for each.
    """


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
