"""A quiet start: the third-party banners and INFO lines that importing the environments prints.

* ``gym`` (the unmaintained package, pulled in by ``robodesk`` and imported by ``crafter`` when
  present) prints a four-line notice to stderr on import, from ``gym_notices``; its entry for the
  installed version is dropped before anything imports ``gym``.
* ``gymnasium_robotics`` (the ``hand`` family) prints a notice about its Adroit envs' rewards
  (envs this package does not use) to stderr on import, from ``farama_notifications``; its
  entries are dropped the same way (gymnasium's own notices are kept).
* dm_control logs through absl ("MUJOCO_GL=egl, attempting to import ...", "MuJoCo library
  version is ..."), PyOpenGL logs "No OpenGL_accelerate module loaded", and torchrl logs every
  storage it initialises, all at INFO; under Hydra (which sends INFO to the console) each run began
  with them. Their loggers are set to WARNING.

A logger whose level the user set already is left alone, and ``RL_LOGGING_LEVEL`` (torchrl's own
switch) wins over this; ``DREAMSMOOTH_VERBOSE=1`` turns all of it off. Importing
``dreamsmooth.envs`` runs it; env worker processes run it again before they build their envs
(``backends/common/env_pool.py``), whatever started them.
"""

from __future__ import annotations

import logging
import os

#: loggers set to WARNING, unless their level was set already
LOGGERS = ("absl", "OpenGL", "OpenGL.acceleratesupport")


def silence_third_party() -> None:
    """Drop gym's and gymnasium-robotics' import notices and set the INFO-chatty loggers to
    WARNING (see the module docstring)."""
    if os.environ.get("DREAMSMOOTH_VERBOSE", "") not in ("", "0"):
        return
    try:
        import gym_notices.notices as gym_notices  # tiny; does not import gym
    except ImportError:
        pass
    else:
        gym_notices.notices.clear()
    try:
        import farama_notifications  # tiny; imports neither gymnasium nor gymnasium_robotics
    except ImportError:
        pass
    else:
        farama_notifications.notifications.pop("gymnasium_robotics", None)
    for name in LOGGERS:
        logger = logging.getLogger(name)
        if logger.level == logging.NOTSET:
            logger.setLevel(logging.WARNING)
    if "RL_LOGGING_LEVEL" not in os.environ:
        # torchrl sets its logger's level itself on import, so this runs after ``import torchrl``
        import torchrl  # noqa: F401

        logging.getLogger("torchrl").setLevel(logging.WARNING)
