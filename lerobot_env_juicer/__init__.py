"""Discovery shim: upstream LeRobot imports distributions named `lerobot_env_*` by that exact module name.

Importing it registers the `juicer` env config, the gymnasium ids and the `juicer_*` policies.
"""

import lerobot_juicer  # noqa: F401
