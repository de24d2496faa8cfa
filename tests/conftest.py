"""Shared pytest setup for roser_lib's tests.

Why these defaults, set before any test module imports roser_lib:
* ROSER_MODE=smoke: tests run at the smallest sizes (book spec, "Run modes"); roser_lib.mode reads
  it, nothing else does. An explicit ROSER_MODE in the environment wins.
* MUJOCO_GL=disable: no rendering backend is needed, and none exists on CI machines.
* TQDM_DISABLE=1: tqdm.auto progress bars would otherwise flood the test log.
"""

import os

for _key, _value in {"ROSER_MODE": "smoke", "MUJOCO_GL": "disable", "TQDM_DISABLE": "1"}.items():
    os.environ.setdefault(_key, _value)
