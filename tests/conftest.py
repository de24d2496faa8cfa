"""Shared pytest setup for roser_lib's tests.

Why these defaults, set before any test module imports roser_lib:
* ROSER_MODE=smoke: tests run at the smallest sizes (book spec, "Run modes"); roser_lib.mode reads
  it, nothing else does. An explicit ROSER_MODE in the environment wins.
* MUJOCO_GL=disable: no rendering backend is needed, and none exists on CI machines.
* TQDM_DISABLE=1: tqdm.auto progress bars would otherwise flood the test log.
* SUBMITIT_LOG_LEVEL=NOCONFIG: submitit configures its log handlers at import time with the
  sys.stdout/sys.stderr of that moment; imported inside a test that captures output (capsys), they
  keep writing to a stream pytest has closed, which fails later submitit tests of the same session.
  Unconfigured, its records go to pytest's own log capture.
"""

import os

for _key, _value in {"ROSER_MODE": "smoke", "MUJOCO_GL": "disable", "TQDM_DISABLE": "1",
                      "SUBMITIT_LOG_LEVEL": "NOCONFIG"}.items():
    os.environ.setdefault(_key, _value)
