"""Weights for torchvision's RAFT: checkpoint files in two layouts, named weights, key mapping.

Two file layouts are read:

- torchvision's: the `state_dict()` of `torchvision.models.optical_flow.raft_large/_small`
  (keys such as `feature_encoder.convnormrelu.0.weight`);
- the original princeton-vl release: the state dict of the authors' `RAFT` module, saved
  from `torch.nn.DataParallel` so every key starts with `module.` (e.g.
  `module.fnet.conv1.weight`); the prefix may also be absent.

Original keys are renamed by the explicit rules of `original_key_to_torchvision`, and the
result must then name exactly the model's tensors with the model's shapes; anything else
is a `WeightsError` that says which file, which variant and what to do.
"""
from __future__ import annotations

import functools
import re
from collections.abc import Mapping
from pathlib import Path
from urllib.parse import urlparse

import torch
from torchvision.models import optical_flow

VARIANTS = ('large', 'small')
_ENUMS = {'large': optical_flow.Raft_Large_Weights, 'small': optical_flow.Raft_Small_Weights}
_BUILDERS = {'large': optical_flow.raft_large, 'small': optical_flow.raft_small}
_PARAM = r'(weight|bias|running_mean|running_var|num_batches_tracked)'
# Index of the norm that belongs to a residual block's downsample branch in the original
# code: BasicBlock (large) has norm1, norm2 + norm3; BottleneckBlock (small) norm1..3 + norm4.
_DOWNSAMPLE_NORM = {'large': '3', 'small': '4'}


class WeightsError(ValueError):
    """RAFT weights that cannot be found, read or matched to the requested variant."""


_ADVICE = {
    variant: (f'point flow.raft.checkpoint (--weights on the command line) at a raft_{variant} '
              'file (original princeton-vl or torchvision layout), or set flow.raft.weights to '
              f"one of {tuple(_ENUMS[variant].__members__)} (torchvision's pretrained weights)")
    for variant in VARIANTS}


def build_model(variant: str) -> torch.nn.Module:
    """torchvision RAFT of the variant ('large' | 'small') with random weights, on the CPU."""
    return _BUILDERS[variant](weights=None, progress=False)


@functools.cache
def expected_shapes(variant: str) -> dict[str, torch.Size]:
    """Name -> shape of every tensor in torchvision's raft_{variant} state dict."""
    with torch.device('meta'):  # shapes only: no memory, no random init cost
        model = build_model(variant)
    return {k: v.shape for k, v in model.state_dict().items()}


def original_key_to_torchvision(key: str, variant: str) -> str | None:
    """torchvision name of a tensor named key in an original RAFT checkpoint, or None.

    key is without the `module.` prefix. None means no rule matches (not a RAFT key).
    """
    encoder = {'fnet': 'feature_encoder', 'cnet': 'context_encoder'}
    rules = (
        (rf'(fnet|cnet)\.conv1\.{_PARAM}', lambda m: f'{encoder[m[1]]}.convnormrelu.0.{m[2]}'),
        (rf'(fnet|cnet)\.norm1\.{_PARAM}', lambda m: f'{encoder[m[1]]}.convnormrelu.1.{m[2]}'),
        (rf'(fnet|cnet)\.conv2\.{_PARAM}', lambda m: f'{encoder[m[1]]}.conv.{m[2]}'),
        (rf'(fnet|cnet)\.(layer\d\.\d)\.conv(\d)\.{_PARAM}',
         lambda m: f'{encoder[m[1]]}.{m[2]}.convnormrelu{m[3]}.0.{m[4]}'),
        (rf'(fnet|cnet)\.(layer\d\.\d)\.norm(\d)\.{_PARAM}',
         lambda m: f'{encoder[m[1]]}.{m[2]}.' + (
             f'downsample.1.{m[4]}' if m[3] == _DOWNSAMPLE_NORM[variant]
             else f'convnormrelu{m[3]}.1.{m[4]}')),
        (rf'(fnet|cnet)\.(layer\d\.\d)\.downsample\.([01])\.{_PARAM}',
         lambda m: f'{encoder[m[1]]}.{m[2]}.downsample.{m[3]}.{m[4]}'),
        (rf'update_block\.encoder\.convc(\d)\.{_PARAM}',
         lambda m: f'update_block.motion_encoder.convcorr{m[1]}.0.{m[2]}'),
        (rf'update_block\.encoder\.convf(\d)\.{_PARAM}',
         lambda m: f'update_block.motion_encoder.convflow{m[1]}.0.{m[2]}'),
        (rf'update_block\.encoder\.conv\.{_PARAM}',
         lambda m: f'update_block.motion_encoder.conv.0.{m[1]}'),
        # ConvGRU (small) has convz/convr/convq; SepConvGRU (large) has a 1x5 pass
        # (convz1 ...) and a 5x1 pass (convz2 ...): torchvision's convgru1 and convgru2.
        (rf'update_block\.gru\.conv([zrq])([12]?)\.{_PARAM}',
         lambda m: f'update_block.recurrent_block.convgru{m[2] or 1}.conv{m[1]}.{m[3]}'),
        (rf'update_block\.flow_head\.conv([12])\.{_PARAM}',
         lambda m: f'update_block.flow_head.conv{m[1]}.{m[2]}'),
        (rf'update_block\.mask\.0\.{_PARAM}', lambda m: f'mask_predictor.convrelu.0.{m[1]}'),
        (rf'update_block\.mask\.2\.{_PARAM}', lambda m: f'mask_predictor.conv.{m[1]}'),
    )
    for pattern, rename in rules:
        match = re.fullmatch(pattern, key)
        if match:
            return rename(match)
    return None


def convert_original(state: Mapping[str, torch.Tensor], variant: str,
                     source: str) -> dict[str, torch.Tensor]:
    """An original-layout state dict renamed to torchvision's names (not yet checked)."""
    converted: dict[str, torch.Tensor] = {}
    for key, tensor in state.items():
        bare = key.removeprefix('module.')
        name = original_key_to_torchvision(bare, variant)
        if name is None:
            raise WeightsError(f'{source}: key {key!r} is not part of an original RAFT '
                               f'checkpoint for raft_{variant}; {_ADVICE[variant]}')
        # The original BasicBlock stores its downsample norm twice (as norm3 and as
        # downsample.1, one module under two names): both copies must agree.
        if name in converted and not torch.equal(converted[name], tensor):
            raise WeightsError(f'{source}: {key!r} disagrees with another copy of {name!r}')
        converted[name] = tensor
    return converted


def layout_of(state: Mapping[str, torch.Tensor]) -> str | None:
    """'original', 'torchvision' or None (neither) for the keys of a state dict."""
    keys = [k.removeprefix('module.') for k in state]
    if any(k.startswith(('fnet.', 'cnet.')) for k in keys):
        return 'original'
    if any(k.startswith(('feature_encoder.', 'context_encoder.')) for k in keys):
        return 'torchvision'
    return None


def to_torchvision(state: Mapping[str, torch.Tensor], variant: str,
                   source: str) -> dict[str, torch.Tensor]:
    """state (either layout) as a torchvision state dict verified against raft_{variant}.

    Raises WeightsError naming source, the variant and a remedy when keys or shapes differ.
    """
    layout = layout_of(state)
    if layout is None:
        sample = list(state)[:3]
        raise WeightsError(
            f'{source} holds no RAFT weights for raft_{variant}: its keys (e.g. {sample}) follow '
            "neither the original layout ('module.fnet.conv1.weight') nor torchvision's "
            f"('feature_encoder.convnormrelu.0.weight'); {_ADVICE[variant]}")
    converted = _convert(state, layout, variant, source)
    problems = _mismatches(converted, variant)
    if problems:
        other = VARIANTS[1 - VARIANTS.index(variant)]
        hint = ''
        if _fits(state, layout, other):
            hint = f" The file holds raft_{other} weights: use backend 'raft_{other}'."
        raise WeightsError(f'{source} does not match raft_{variant} ({layout} layout): '
                           f'{problems}.{hint} {_ADVICE[variant][0].upper()}'
                           f'{_ADVICE[variant][1:]}')
    return converted


def _convert(state: Mapping[str, torch.Tensor], layout: str, variant: str,
             source: str) -> dict[str, torch.Tensor]:
    """state renamed to torchvision's keys; a `module.` (DataParallel) prefix is dropped."""
    if layout == 'original':
        return convert_original(state, variant, source)
    return {key.removeprefix('module.'): tensor for key, tensor in state.items()}


def _mismatches(converted: dict[str, torch.Tensor], variant: str) -> str:
    """'' if converted names raft_{variant}'s tensors with their shapes, else what differs.

    Adds missing BatchNorm batch counters to converted: they only matter in training and
    files saved before PyTorch 0.4.1 lack them, so they are no reason to refuse a file.
    """
    expected = expected_shapes(variant)
    for key in expected:
        if key.endswith('num_batches_tracked') and key not in converted:
            converted[key] = torch.zeros((), dtype=torch.long)
    missing = [k for k in expected if k not in converted]
    unexpected = [k for k in converted if k not in expected]
    shapes = [f'{k} {tuple(converted[k].shape)} != {tuple(shape)}'
              for k, shape in expected.items() if k in converted and converted[k].shape != shape]
    parts = [f'{len(items)} {what} (e.g. {items[:2]})' for what, items in
             (('missing keys', missing), ('unexpected keys', unexpected),
              ('shape mismatches', shapes)) if items]
    return '; '.join(parts)


def _fits(state: Mapping[str, torch.Tensor], layout: str, variant: str) -> bool:
    """True if state, read in layout, fits raft_{variant} exactly."""
    try:
        converted = _convert(state, layout, variant, '')
    except WeightsError:
        return False
    return not _mismatches(converted, variant)


def read_checkpoint(path: str | Path, variant: str) -> dict[str, torch.Tensor]:
    """The tensors of a checkpoint file, verified and renamed for raft_{variant}.

    Raises WeightsError if the file is missing, unreadable (truncated, not a .pth) or does
    not fit raft_{variant}.
    """
    path = Path(path)
    if not path.is_file():
        what = ('is a folder, not a file' if path.is_dir() else
                'is not a regular file (a device, a FIFO ...)' if path.exists() else
                'does not exist')
        raise WeightsError(f'checkpoint file {path} for raft_{variant} {what}; '
                           f'{_ADVICE[variant]}')
    try:
        state = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # torch raises several types for a damaged file
        raise WeightsError(f'checkpoint file {path} for raft_{variant} could not be read '
                           f'({type(exc).__name__}: {exc}); the file may be truncated or not a '
                           f'PyTorch state dict: download it again, or '
                           f'{_ADVICE[variant]}') from exc
    if not (isinstance(state, Mapping) and state
            and all(isinstance(v, torch.Tensor) for v in state.values())):
        raise WeightsError(f'checkpoint file {path} for raft_{variant} does not hold a state dict '
                           f'(a mapping of parameter names to tensors); {_ADVICE[variant]}')
    return to_torchvision(state, variant, f'checkpoint file {path}')


def cached_weights_path(variant: str, name: str) -> Path:
    """Where torch.hub keeps the file of torchvision's named weights (may not exist yet)."""
    weights = named_weights(variant, name)
    return Path(torch.hub.get_dir()) / 'checkpoints' / Path(urlparse(weights.url).path).name


def named_weights(variant: str, name: str):
    """torchvision's weights enum member raft_{variant} / name ('C_T_V2', 'DEFAULT', ...)."""
    enum = _ENUMS[variant]
    if name not in enum.__members__:
        raise WeightsError(f'weights for raft_{variant} must be one of '
                           f'{tuple(enum.__members__)}, got {name!r}')
    return enum[name]


def read_named(variant: str, name: str, *, download: bool) -> dict[str, torch.Tensor]:
    """Tensors of torchvision's named weights: from the torch cache, else downloaded there."""
    url = named_weights(variant, name).url
    cached = cached_weights_path(variant, name)
    if cached.is_file():
        return read_checkpoint(cached, variant)
    remedy = (f'copy {url} to {cached} (or set TORCH_HOME to a folder holding '
              f"hub/checkpoints/{cached.name}), or point flow.raft.checkpoint (--weights on the "
              f'command line) at a local raft_{variant} file')
    if not download:
        raise WeightsError(f'weights {name!r} for raft_{variant} are not in the torch cache '
                           f'({cached}) and download is off: {remedy}')
    try:
        state = torch.hub.load_state_dict_from_url(url, progress=False, check_hash=True,
                                                   weights_only=True)
    except Exception as exc:  # no network, proxy, bad hash: all end the same way
        raise WeightsError(f'weights {name!r} for raft_{variant} could not be downloaded from '
                           f'{url} ({type(exc).__name__}: {exc}): {remedy}') from exc
    return to_torchvision(state, variant, f'downloaded weights {url}')
