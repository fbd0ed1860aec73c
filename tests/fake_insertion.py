"""The fake insertion cell and scripted pi_vis shared by the tests of Algorithm 1's tree and of the trial harness."""
from drivers import frames
from drivers.fake import DEFAULT_START_POSE, make_fake_cell

T_R_H = frames.translation(z_m=-0.05) @ DEFAULT_START_POSE  # target 5 cm below the start, top-down
Z_MIN = 0.003  # the alignment pose is 6 mm above T~_R_h T_p_G
GRASP = (0.001, -0.004, 0.05)  # what the scripted pi_tac predicts


class ScriptedVis:
    """pi_vis returning a scripted sequence of actions (then the last one); records its inputs."""

    def __init__(self, actions):
        self.actions = [tuple(a) for a in actions]
        self.inputs = []

    def __call__(self, image, g):
        self.inputs.append(tuple(g))
        return self.actions[min(len(self.inputs) - 1, len(self.actions) - 1)]


def contact_cell(plane_below_align_m, stiffness=6000.0, **arm):
    """Fake cell whose contact plane lies ``plane_below_align_m`` below the alignment pose's height."""
    align_z = float((frames.translation(z_m=2 * Z_MIN) @ T_R_H @ frames.grasp_offset(*GRASP))[2, 3])
    return make_fake_cell(arm=dict(contact_height_m=align_z - plane_below_align_m,
                                   contact_stiffness_n_per_m=stiffness, motion_ticks=2, **arm))


def motions(cell):
    return [c for c in cell.arm.calls if c[0] in ("move_to", "move_by")]
