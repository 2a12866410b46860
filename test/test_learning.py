"""The sensorimotor reward really learns: the inverse model recovers the motor action from what moved,
and it scores views that show the moving object higher than views that do not."""
import numpy as np
import pytest
import torch

from sugarl_ros.agent import InverseModel, sugarl_reward
from sugarl_ros.config import AgentConfig

SIZE, SQUARE, MAX_SHIFT = 36, 6, 4


def pairs(n, rng, visible=True):
    """Frame pairs where a white square moves by round(4 * action) pixels; invisible: the object is out of view."""
    actions = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    before = np.zeros((n, 3, SIZE, SIZE), np.uint8)
    after = np.zeros_like(before)
    if visible:
        for i, (ax, ay) in enumerate(actions):
            x, y = rng.integers(MAX_SHIFT, SIZE - SQUARE - MAX_SHIFT, 2)
            dx, dy = int(round(MAX_SHIFT * ax)), int(round(MAX_SHIFT * ay))
            before[i, :, y:y + SQUARE, x:x + SQUARE] = 255
            after[i, :, y + dy:y + dy + SQUARE, x + dx:x + dx + SQUARE] = 255
    return torch.from_numpy(before).float(), torch.from_numpy(after).float(), torch.from_numpy(actions)


@pytest.mark.parametrize("bf16", [False, True], ids=["fp32", "bf16"])
def test_inverse_model_learns_the_action_and_prefers_views_of_the_moving_object(bf16):
    """Also checks that learning under bfloat16 autocast (the fast CPU path) is unchanged."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    model = InverseModel(2, SIZE, AgentConfig(hidden_dim=128, feature_dim=32))
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(400):
        f, g, a = pairs(64, rng)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
            predicted = model(f, g).float()
        loss = torch.nn.functional.mse_loss(predicted, a)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        f, g, a = pairs(512, rng)
        error = ((model(f, g) - a) ** 2).mean().item()
        mean_error = ((a - a.mean(0)) ** 2).mean().item()   # predicting the mean action: ~1/3
        seen = sugarl_reward(model(f, g), a).mean().item()
        f0, g0, a0 = pairs(512, rng, visible=False)
        unseen = sugarl_reward(model(f0, g0), a0).mean().item()
    print(f"inverse-model error {error:.4f} vs mean-action {mean_error:.4f}; r_sugarl seen {seen:.4f} unseen {unseen:.4f}")
    assert error < 0.25 * mean_error, (error, mean_error)
    assert seen > unseen + 0.1, (seen, unseen)
