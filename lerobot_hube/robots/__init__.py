"""The robots room: robot specs (specs/*.toml), Pinocchio models and body parameters (model), the
two-stage CLIK (clik), MuJoCo scenes (mujoco_scene) and offscreen rendering (render).

Nothing is imported here so that `hube robots list` stays fast; import the submodules.
"""
