"""The active-camera Robosuite env (plain Python, gymnasium API) and its ROS node.

MuJoCo picks its OpenGL backend when it is first imported: headless EGL unless the user chose another
(MUJOCO_GL=osmesa, glfw). This is the one place that default is set; every import of mujoco in the
project goes through this package.
"""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
