"""The top-level CLI imports a stage's module only when its command is used."""

import importlib
import subprocess
import sys
from pathlib import Path

from scapecap.cli import COMMANDS


def test_lazy_names_match_the_commands():
    for name, module, attr in COMMANDS:
        assert getattr(importlib.import_module(module), attr).name == name


def test_subcommand_imports_only_its_stage():
    code = ("import sys; from scapecap.cli import main\n"
            "try:\n    main(['subtract-background', '--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in sys.modules if m.startswith('scapecap.') and m.count('.') == 1))")
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True).stdout
    loaded = out.strip().splitlines()[-1]
    assert "scapecap.background" in loaded
    assert "scapecap.track" not in loaded and "scapecap.fit" not in loaded


def test_default_jobs_are_the_cpus_this_process_may_use():
    import os

    from scapecap.cpus import available_cpus, available_memory_bytes, default_jobs

    assert available_cpus() == len(os.sched_getaffinity(0)) >= 1
    assert default_jobs() == available_cpus()
    mem = available_memory_bytes()
    assert mem is not None and mem > 0
    assert default_jobs(mem // 2 + 1) == 1  # memory for one worker only
    assert default_jobs(1) == available_cpus()
