"""A Fast DDS profile for the package's nodes, unless the user brought their own.

Reliable image topics are large (1.4 MB at 800x600): Fast DDS sends each as ~23 UDP
fragments, and when a subscriber process is busy for a moment the kernel drops one.  The
writer repairs a lost fragment only after its next heartbeat, every 3 s by default, so the
live ``sim`` stalled for 2.2-2.3 s in about one 6 s run of three on the 2-core machine
(``scripts/bench_sim --check-hz``, 17 instead of 30 pairs/s).  ``fastdds_writers.xml`` sets a
50 ms heartbeat; nothing else.  It is a writer setting, so the SLAM node on the other end
needs no change.  Loaded through ``FASTRTPS_DEFAULT_PROFILES_FILE``, which Fast DDS reads when
the process makes its first participant: :func:`use_package_profile` must run before
``rclpy.init``.  A profile file the user set (either variable) or another RMW is left alone.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import MutableMapping

#: The variables Fast DDS 2.x (Jazzy) and 3.x read for an XML profile file.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: RMW implementations built on Fast DDS; unset RMW_IMPLEMENTATION means Jazzy's default.
FASTDDS_RMWS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
PROFILE_PATH = Path(__file__).with_name('fastdds_writers.xml')


def use_package_profile(environ: MutableMapping[str, str] = os.environ) -> Path | None:
    """Point Fast DDS at :data:`PROFILE_PATH` if nothing else is configured; the path or None."""
    if any(environ.get(name) for name in PROFILE_VARIABLES):
        return None
    if environ.get('RMW_IMPLEMENTATION', FASTDDS_RMWS[0]) not in FASTDDS_RMWS:
        return None
    if not PROFILE_PATH.is_file():
        return None
    environ[PROFILE_VARIABLES[0]] = str(PROFILE_PATH)
    return PROFILE_PATH
