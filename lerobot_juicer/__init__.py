"""lerobot-juicer: JUICER furniture assembly (MuJoCo envs, policies, data tools) as a LeRobot plugin.

Importing the package registers the gymnasium ids (`lerobot_juicer/OneLeg-v0`, ...), the LeRobot env
config `--env.type=juicer` and the policies `--policy.type=juicer_diffusion` / `juicer_mlp`.
"""

from lerobot_juicer import envs  # noqa: F401  (gym ids + EnvConfig "juicer")
from lerobot_juicer import policies  # noqa: F401  (PreTrainedConfig "juicer_diffusion", "juicer_mlp")

__version__ = "0.1.0"
