"""What a controller is doing at a step: the outcome every controller kind reports and the
loop reads (one definition of which outcomes end an episode: :attr:`Status.ends_episode`)."""

from __future__ import annotations

from enum import Enum

__all__ = ["Status"]


class Status(str, Enum):
    """What the controller is doing at a step.

    APPROACHING: driving the tip onto the contour (eq. 4, no contact yet).
    FOLLOWING: in contact, falsifying reached set-points and moving on (eq. 5-7).
    COMPLETED: the whole contour has been visited (M(t) exhausted along the contour); u = 0.
    STUCK: no progress for ``stuck_time_s`` while the error is not small (the law keeps
        running; the episode should end).
    GHOST: the tip reached a point whose two images lie on the contour's images with
        inconsistent orientation (a false stereo match, off the contour); u = 0.
    DEGENERATE: at contact the contour lies (locally) in an epipolar plane: the two views
        cannot locate it; u = 0.
    AMBIGUOUS: M(t) was exhausted, but over more than ``max_unverified_fraction`` of the
        contour the images could not confirm the pairing of the two set-points (epipolar
        tangency zones that the map crossed without a conditioned match, or whose observed
        pairing uncertainty exceeded ``max_exit_jump_mm`` while the tip's own two images put it
        more than ``max_tip_deviation_mm`` off), or the chain skipped arcs the tip's
        image never came within ε of (the tip cut across them): the traversal may have left the
        contour there, so it is not reported as ``completed``; u = 0. Or, at a set-point chosen
        in one image and held, the tip is on both set-points but the other image cannot place
        it along the target's viewing ray (an epipolar tangency there); u = 0.
    REACHED: the set-point chosen in one image (``controller.target_camera``/``target_px``) was
        reached, the other image confirming the tip's place along the target's viewing ray,
        and, with ``after_target = "hold"``, the tip stays there; u = 0.
    """

    APPROACHING = "approaching"
    FOLLOWING = "following"
    COMPLETED = "completed"
    STUCK = "stuck"
    GHOST = "ghost"
    DEGENERATE = "degenerate"
    AMBIGUOUS = "ambiguous"
    REACHED = "reached"

    @property
    def terminal(self) -> bool:
        """The controller's last word (u = 0 from here on)."""
        return self in (Status.COMPLETED, Status.GHOST, Status.DEGENERATE, Status.AMBIGUOUS, Status.REACHED)

    @property
    def ends_episode(self) -> bool:
        """An episode stops here: every terminal status, and STUCK."""
        return self.terminal or self is Status.STUCK
