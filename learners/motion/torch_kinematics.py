"""Forward kinematics of learners/motion/kinematics.py's chains in torch, so that autograd gives
gradients through the arm: the legible motion's joint trajectory is scored on where the
hand is and which way it faces, and those come from the joints. Checked against the numpy
chain (tests/learners/legibility/test_legible.py)."""

from __future__ import annotations

import torch

from learners.motion.kinematics import Chain


class TorchChain:
    """A Chain's frames as a differentiable function of the joints (float64)."""

    def __init__(self, chain: Chain):
        self.chain = chain
        self.origins = [torch.as_tensor(j.origin, dtype=torch.float64) for j in chain.joints]
        self.index, self.skews, self.skews2, counter = [], [], [], 0
        for joint in chain.joints:
            self.index.append(counter if joint.moves else -1)
            counter += joint.moves
            skew = None
            if joint.moves:
                x, y, z = (float(v) for v in joint.axis)
                skew = torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=torch.float64)
            self.skews.append(skew)
            self.skews2.append(None if skew is None else skew @ skew)

    def frames(self, q: torch.Tensor) -> torch.Tensor:
        """Every child link's frame for N configurations (N, dof): (N, L, 4, 4)."""
        q = torch.atleast_2d(q)
        n = q.shape[0]
        frame = torch.eye(4, dtype=torch.float64).expand(n, 4, 4)
        sines, cosines = torch.sin(q), 1.0 - torch.cos(q)
        out = []
        for k, origin in enumerate(self.origins):
            frame = frame @ origin
            i = self.index[k]
            if i >= 0:
                turn = (
                    torch.eye(3, dtype=torch.float64)
                    + self.skews[k] * sines[:, i, None, None]
                    + self.skews2[k] * cosines[:, i, None, None]
                )
                rotation = frame[:, :3, :3] @ turn
                top = torch.cat([rotation, frame[:, :3, 3:]], dim=2)
                frame = torch.cat([top, frame[:, 3:]], dim=1)
            out.append(frame)
        return torch.stack(out, dim=1)

    def link_pose(self, q: torch.Tensor, link: int) -> tuple[torch.Tensor, torch.Tensor]:
        """One link's position (N, 3) and rotation (N, 3, 3)."""
        frame = self.frames(q)[:, link]
        return frame[:, :3, 3], frame[:, :3, :3]
