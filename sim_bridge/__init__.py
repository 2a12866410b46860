"""The simulators (the active-camera Robosuite env, Atari behind a foveal crop: plain Python, gymnasium
API), their backends' runtimes (`sim_bridge.backends`, chosen by `sugarl_ros.core.backends`) and the
sim_bridge node that runs any of them.

MuJoCo picks its OpenGL backend when it is first imported: headless EGL unless the user chose another
(MUJOCO_GL=osmesa, glfw). This is the one place that default is set; every import of mujoco in the
project goes through this package.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
