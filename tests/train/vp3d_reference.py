"""VideoPose3D's dense temporal model in plain PyTorch, and checkpoints in run.py's layout.

The test oracle for `liftkit import videopose3d` (tests/train/test_videopose3d_checkpoint.py):
written from the paper (Pavllo et al., CVPR 2019, Fig. 2) and VideoPose3D's state-dict names,
kept independent of liftkit's C++ model. A block i >= 0 of the dense model is

    y = x[crop] + Drop(ReLU(BN(Conv_1x1( Drop(ReLU(BN(Conv_w,d(x)))) ))))

with w = filter_widths[i + 1] and dilation d = w0 * ... * w_i, so every block sees
exactly the frames its input layer produced; Conv_w,d loses (w - 1) * d frames, which the
residual crops from x: evenly from both ends, or (causal) all from the left, so output frame t
never depends on a later input frame.
"""

import collections

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F


class ReferenceTemporalModel(nn.Module):
    """forward([B, T, J_in, 2]) -> [B, T - R + 1, J_out, 3], R = product of filter_widths.

    Parameter and buffer names are VideoPose3D's (expand_conv, expand_bn, layers_conv.{k},
    layers_bn.{k}, shrink), so its state dict is a run.py 'model_pos'."""

    def __init__(self, joints_in, joints_out, filter_widths, channels, causal=False, dropout=0.25):
        super().__init__()
        if any(w % 2 == 0 for w in filter_widths):
            raise ValueError(f"filter widths must be odd, got {filter_widths}")
        self.joints_out = joints_out
        self.causal = causal
        self.dropout = dropout
        self.expand_conv = nn.Conv1d(2 * joints_in, channels, filter_widths[0], bias=False)
        self.expand_bn = nn.BatchNorm1d(channels, momentum=0.1)
        convs, norms, self.crops = [], [], []
        dilation = filter_widths[0]
        for w in filter_widths[1:]:
            convs += [nn.Conv1d(channels, channels, w, dilation=dilation, bias=False),
                      nn.Conv1d(channels, channels, 1, bias=False)]
            norms += [nn.BatchNorm1d(channels, momentum=0.1), nn.BatchNorm1d(channels, momentum=0.1)]
            self.crops.append((w - 1) * dilation)  # frames the wide conv loses, both ends together
            dilation *= w
        self.layers_conv = nn.ModuleList(convs)
        self.layers_bn = nn.ModuleList(norms)
        self.shrink = nn.Conv1d(channels, 3 * joints_out, 1)
        self.filter_widths = list(filter_widths)

    def receptive_field(self):
        return int(np.prod(self.filter_widths))

    def _act(self, x):
        return F.dropout(F.relu(x), self.dropout, self.training)

    def forward(self, x):
        b, t = x.shape[0], x.shape[1]
        h = self._act(self.expand_bn(self.expand_conv(x.reshape(b, t, -1).transpose(1, 2))))
        for i, crop in enumerate(self.crops):  # h: [B, C, frames]
            first = crop if self.causal else crop // 2
            residual = h[:, :, first:h.shape[2] - crop + first]
            h = self._act(self.layers_bn[2 * i](self.layers_conv[2 * i](h)))
            h = residual + self._act(self.layers_bn[2 * i + 1](self.layers_conv[2 * i + 1](h)))
        y = self.shrink(h)  # [B, 3 * J_out, T - R + 1]; channel 3j + d is joint j, axis d
        return y.transpose(1, 2).reshape(b, y.shape[2], self.joints_out, 3)


def randomise_batch_norm(model, generator):
    """Statistics and affine terms far from a fresh layer's (mean 0, var 1, weight 1, bias 0),
    so a wrongly folded or ignored batch norm changes the outputs by far more than rounding."""
    for m in model.modules():
        if isinstance(m, nn.BatchNorm1d):
            c = m.num_features
            with torch.no_grad():
                m.running_mean.copy_(0.3 * torch.randn(c, generator=generator))
                m.running_var.copy_(torch.exp(torch.empty(c).uniform_(-1.5, 1.5, generator=generator)))
                m.weight.copy_(torch.empty(c).uniform_(0.5, 2.0, generator=generator))
                m.bias.copy_(0.3 * torch.randn(c, generator=generator))
                m.num_batches_tracked.fill_(12345)


def run_py_dict(model_state, seed=0, epoch=17, optimizer_state=None):
    """The dict run.py saves after an epoch; 'random_state' is the training sampler's numpy
    RandomState itself, as run.py stores it (not a plain tensor or number)."""
    return {"epoch": epoch, "lr": 1e-3 * 0.95 ** (epoch - 1),
            "random_state": np.random.RandomState(1234 + seed),
            "optimizer": optimizer_state if optimizer_state is not None else {"state": {}},
            "model_pos": model_state}


def make_run_py_checkpoint(path, filter_widths, channels, joints, causal=False, legacy=True,
                           seed=0, data_parallel_prefix=False):
    """Writes a run.py-style checkpoint of a ReferenceTemporalModel with random weights and
    random batch-norm statistics; returns the model in eval mode. legacy: torch.save's pre-zip
    format, as the published VideoPose3D files use."""
    generator = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = ReferenceTemporalModel(joints, joints, filter_widths, channels, causal=causal)
        # One AMSGrad step, as run.py trains, so 'optimizer' holds tensors like a real file's.
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, amsgrad=True)
        x = torch.randn(4, model.receptive_field(), joints, 2)
        model(x).square().mean().backward()
        optimizer.step()
    randomise_batch_norm(model, generator)
    model.eval()
    prefix = "module." if data_parallel_prefix else ""
    state = collections.OrderedDict((prefix + k, v.detach().clone())
                                    for k, v in model.state_dict().items())
    torch.save(run_py_dict(state, seed=seed, optimizer_state=optimizer.state_dict()), path,
               _use_new_zipfile_serialization=not legacy)
    return model
