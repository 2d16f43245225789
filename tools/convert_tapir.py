#!/usr/bin/env python3
"""Converts an official TAPIR / BootsTAPIR checkpoint (.pt or Haiku .npy) to safetensors.

The published checkpoints (storage.googleapis.com/dm-tapnet/, Apache-2.0) come in two forms.
The PyTorch ones are plain fp32 state_dicts of tapnet/torch/tapir_model.py; the names are kept
(`resnet_torch.*`, `torch_cost_volume_track_mods.*`, `torch_pips_mixer.*`, `extra_convs.*`):

    tapir_checkpoint_panning.pt             TAPIR           31,072,327 parameters
    bootstap/bootstapir_checkpoint_v2.pt    BootsTAPIR      54,699,335 parameters, 218,886,140 B
    bootstap/causal_bootstapir_checkpoint.pt  online (causal) BootsTAPIR

    python3 tools/convert_tapir.py bootstapir_checkpoint_v2.pt bootstapir_v2.safetensors

The JAX ones (same names with `.npy`: tapir_checkpoint_panning.npy,
bootstap/bootstapir_checkpoint_v2.npy, bootstap/causal_bootstapir_checkpoint.npy) are the
`{'params': ..., 'state': ...}` dict that tapnet's colabs read with
`np.load(path, allow_pickle=True).item()`: Haiku parameters of tapnet/models/tapir_model.py,
`{module_name: {param_name: array}}` with Haiku layouts. They are renamed and re-laid-out to
exactly the torch state_dict above (conv HWIO -> OIHW, depthwise Conv1D [k, 1, C] -> [C, 1, k],
Linear [in, out] -> [out, in], LayerNorm / InstanceNorm scale, offset -> weight, bias), so the
output is the same whichever form was converted:

    python3 tools/convert_tapir.py bootstapir_checkpoint_v2.npy bootstapir_v2.safetensors

The form is told from the file's first bytes, not its name. The Haiku pickle is read with an
unpickler that builds only numpy arrays and plain containers (anything else in the file, such as
optimizer state, becomes an inert placeholder and is not used); the Haiku `state` holds nothing
that TAPIR uses (its ResNet uses InstanceNorm, which has no running statistics), and is ignored.
tools/check_tapir_haiku.py checks the mapping end to end against tapnet's JAX and torch models.

The variant is reported from the shapes (mixer input 486 = TAPIR, 535 = BootsTAPIR; ExtraConvs
present or not). Causal and offline BootsTAPIR have the same shapes and names (in both forms):
the file name is recorded in the metadata, and the tracker takes causal/offline as an explicit
option. Needs numpy, torch and safetensors (tools/requirements-tapir.txt); the torch pickle is
loaded with weights_only=True.
"""
import argparse
import os
import pickle
import sys
import warnings

import numpy as np
import torch
from safetensors.torch import save_file

# Known (mixer input width, ExtraConvs present) pairs.
VARIANTS = {(486, False): "TAPIR", (535, True): "BootsTAPIR"}

NPY_MAGIC = b"\x93NUMPY"


class ConversionError(Exception):
    pass


def variant_of(source, mixer_in, extra):
    variant = VARIANTS.get((mixer_in, extra))
    if variant is None:
        raise ConversionError(
            f"{source}: mixer input {mixer_in} with extra_convs={extra} is no known variant"
        )
    return variant


# ---------------------------------------------------------------- torch .pt


def load_torch(path):
    state = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(state, dict) or "torch_pips_mixer.linear.weight" not in state:
        raise ConversionError(f"{path}: no 'torch_pips_mixer.linear.weight': not a TAPIR state_dict")
    mixer_in = state["torch_pips_mixer.linear.weight"].shape[1]
    extra = any(k.startswith("extra_convs.") for k in state)
    variant = variant_of(path, mixer_in, extra)
    tensors = {k: v.detach().to(torch.float32).contiguous() for k, v in state.items()}
    return tensors, variant


# ---------------------------------------------------------------- Haiku .npy


class _Placeholder:
    """Stands for any class the checkpoint's pickle names outside the allow-list."""

    qualname = "?"

    def __new__(cls, *args, **kwargs):
        return object.__new__(cls)

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state):
        pass

    def __repr__(self):
        return f"<placeholder for {self.qualname}>"


class _SafeUnpickler(pickle.Unpickler):
    """Builds numpy arrays, dtypes and scalars; every other global becomes a _Placeholder."""

    ALLOWED = {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("collections", "OrderedDict"),
    }

    def find_class(self, module, name):
        if (module, name) in self.ALLOWED:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # numpy 2 warns on numpy.core
                return super().find_class(module, name)
        if module == "numpy.dtypes" and name.endswith("DType"):  # e.g. Float32DType
            return super().find_class(module, name)
        return type(name, (_Placeholder,), {"qualname": f"{module}.{name}"})


def load_npy_object(path):
    """The equivalent of np.load(path, allow_pickle=True).item(), without running the pickle."""
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(f)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(f)
        if dtype != np.dtype(object) or shape != ():
            raise ConversionError(
                f"{path}: a {dtype} array of shape {shape}, not a pickled checkpoint dict"
            )
        arr = _SafeUnpickler(f, encoding="latin1").load()
    obj = arr.item() if isinstance(arr, np.ndarray) else arr
    if not isinstance(obj, dict):
        raise ConversionError(f"{path}: holds a {type(obj).__name__}, not a checkpoint dict")
    return obj


class HaikuParams:
    """Reads Haiku params with their expected shapes, naming what is missing or misshapen."""

    def __init__(self, source, params, prefix):
        self.source = source
        self.params = params
        self.prefix = prefix
        self.used = set()

    def has(self, module):
        return self.prefix + module in self.params

    def get(self, module, name, shape):
        full = self.prefix + module
        if full not in self.params:
            raise ConversionError(f"{self.source}: Haiku module '{full}' is missing")
        mod = self.params[full]
        if not isinstance(mod, dict) or name not in mod:
            have = sorted(mod) if isinstance(mod, dict) else type(mod).__name__
            raise ConversionError(
                f"{self.source}: Haiku module '{full}' has no '{name}' (it has {have})"
            )
        value = mod[name]
        if isinstance(value, _Placeholder):
            raise ConversionError(
                f"{self.source}: '{full}/{name}' is a pickled {value.qualname}; only numpy"
                " arrays are read (save the params with jax.device_get / np.asarray)"
            )
        if not isinstance(value, np.ndarray):
            raise ConversionError(
                f"{self.source}: '{full}/{name}' is a {type(value).__name__}, not an array"
            )
        if tuple(value.shape) != tuple(shape):
            raise ConversionError(
                f"{self.source}: '{full}/{name}' has shape {tuple(value.shape)},"
                f" expected {tuple(shape)}"
            )
        self.used.add((full, name))
        return value

    def unused(self):
        out = []
        for module in sorted(self.params):
            entries = self.params[module]
            names = sorted(entries) if isinstance(entries, dict) else ["?"]
            out += [f"{module}/{n}" for n in names if (module, n) not in self.used]
        return out


# Haiku layout -> torch layout.
def conv2d(w):  # HWIO -> OIHW
    return w.transpose(3, 2, 0, 1)


def depthwise1d(w):  # [k, 1, C] -> [C, 1, k]
    return w.transpose(2, 1, 0)


def linear(w):  # [in, out] -> [out, in]
    return w.T


def haiku_to_torch(source, params):
    """Maps Haiku TAPIR params to tapnet/torch/tapir_model.py state_dict names and layouts."""
    prefix = "tapir/~/"
    if not any(k.startswith(prefix) for k in params):
        raise ConversionError(
            f"{source}: no Haiku module starts with '{prefix}' (found e.g. {sorted(params)[:3]})"
        )
    hk = HaikuParams(source, params, prefix)
    out = {}

    def put(torch_name, value):
        out[torch_name] = torch.from_numpy(np.ascontiguousarray(value, dtype=np.float32))

    # The mixer input width tells the pyramid level (486: 0, 535: 1).
    mixer_w = params.get(prefix + "pips_mlp_mixer/linear", {}).get("w")
    if not isinstance(mixer_w, np.ndarray) or mixer_w.ndim != 2:
        hk.get("pips_mlp_mixer/linear", "w", (486, 512))  # names what is missing
        raise ConversionError(
            f"{source}: '{prefix}pips_mlp_mixer/linear/w' has shape {np.shape(mixer_w)},"
            " expected (486 or 535, 512)"
        )
    mixer_in = mixer_w.shape[0]
    extra = hk.has("extra_convs/layer_norm")
    variant = variant_of(source, mixer_in, extra)

    # ResNet-18 v2 with InstanceNorm (tapnet/models/resnet.py, torch nets.ResNet).
    res = "resnet/~/"
    put("resnet_torch.initial_conv.weight", conv2d(hk.get(res + "initial_conv", "w", (7, 7, 3, 64))))
    channels = (64, 128, 256, 256)
    for g, cout in enumerate(channels):
        for b in range(2):
            cin = (channels[g - 1] if g else 64) if b == 0 else cout
            hm = f"{res}block_group_{g}/~/block_{b}/~/"
            tn = f"resnet_torch.block_groups.{g}.blocks.{b}."
            if b == 0:
                w = hk.get(hm + "shortcut_conv", "w", (1, 1, cin, cout))
                put(tn + "proj_conv.weight", conv2d(w))
            for i, ci in enumerate((cin, cout)):  # bn_0 normalises the input, bn_1 conv_0's
                put(tn + f"bn_{i}.weight", hk.get(hm + f"instancenorm_{i}", "scale", (ci,)))
                put(tn + f"bn_{i}.bias", hk.get(hm + f"instancenorm_{i}", "offset", (ci,)))
            put(tn + "conv_0.weight", conv2d(hk.get(hm + "conv_0", "w", (3, 3, cin, cout))))
            put(tn + "conv_1.weight", conv2d(hk.get(hm + "conv_1", "w", (3, 3, cout, cout))))

    # Cost-volume heads.
    heads = (
        ("hid1", "cost_volume_regression_1", (3, 3, 1, 16), conv2d),
        ("hid2", "cost_volume_regression_2", (3, 3, 16, 1), conv2d),
        ("hid3", "cost_volume_occlusion_1", (3, 3, 16, 32), conv2d),
        ("hid4", "cost_volume_occlusion_2", (32, 16), linear),
        ("occ_out", "occlusion_out", (16, 2), linear),
    )
    for tname, hname, shape, fix in heads:
        tn = f"torch_cost_volume_track_mods.{tname}."
        put(tn + "weight", fix(hk.get(hname, "w", shape)))
        put(tn + "bias", hk.get(hname, "b", shape[-1:]))

    # PIPs mixer: Haiku names blocks block, block_1, ..., and the two depthwise convs of a
    # block mlp1_up, mlp1_up_1 (both are created as 'mlp1_up').
    hidden, dim = 512, 4 + 128 + 256
    mm = "pips_mlp_mixer/"
    tm = "torch_pips_mixer."
    put(tm + "linear.weight", linear(hk.get(mm + "linear", "w", (mixer_in, hidden))))
    put(tm + "linear.bias", hk.get(mm + "linear", "b", (hidden,)))
    for i in range(12):
        hb = mm + ("block" if i == 0 else f"block_{i}") + "/"
        tb = f"{tm}blocks.{i}."
        put(tb + "layer_norm.weight", hk.get(hb + "layer_norm", "scale", (hidden,)))
        for conv in ("mlp1_up", "mlp1_up_1"):
            put(tb + conv + ".weight", depthwise1d(hk.get(hb + conv, "w", (3, 1, 4 * hidden))))
            put(tb + conv + ".bias", hk.get(hb + conv, "b", (4 * hidden,)))
        put(tb + "layer_norm_1.weight", hk.get(hb + "layer_norm_1", "scale", (hidden,)))
        for lin, shape in (("mlp2_up", (hidden, 4 * hidden)), ("mlp2_down", (4 * hidden, hidden))):
            put(f"{tb}conv_channels_mixer.{lin}.weight", linear(hk.get(hb + lin, "w", shape)))
            put(f"{tb}conv_channels_mixer.{lin}.bias", hk.get(hb + lin, "b", shape[-1:]))
    put(tm + "layer_norm.weight", hk.get(mm + "layer_norm", "scale", (hidden,)))
    put(tm + "linear_1.weight", linear(hk.get(mm + "linear_1", "w", (hidden, dim))))
    put(tm + "linear_1.bias", hk.get(mm + "linear_1", "b", (dim,)))

    # ExtraConvs (BootsTAPIR): layer i is layer_norm_i, conv2_d_{2i}, conv2_d_{2i+1}.
    if extra:
        sfx = lambda n: "" if n == 0 else f"_{n}"  # noqa: E731
        for i in range(5):
            te = f"extra_convs.blocks.{i}."
            ln = f"extra_convs/layer_norm{sfx(i)}"
            put(te + "layer_norm.weight", hk.get(ln, "scale", (256,)))
            put(te + "layer_norm.bias", hk.get(ln, "offset", (256,)))
            for tconv, n, shape in (("conv", 2 * i, (3, 3, 256, 1024)),
                                    ("conv_1", 2 * i + 1, (3, 3, 1024, 256))):
                hc = f"extra_convs/conv2_d{sfx(n)}"
                put(f"{te}{tconv}.weight", conv2d(hk.get(hc, "w", shape)))
                put(f"{te}{tconv}.bias", hk.get(hc, "b", shape[-1:]))

    return out, variant, hk.unused()


def load_haiku(path):
    ckpt = load_npy_object(path)
    params = ckpt.get("params", ckpt)
    if not isinstance(params, dict) or not all(isinstance(v, dict) for v in params.values()):
        found = params if isinstance(params, _Placeholder) else type(params).__name__
        raise ConversionError(
            f"{path}: 'params' is not a Haiku {{module: {{param: array}}}} dict of plain dicts"
            f" (found {found}; checkpoint keys {sorted(map(str, ckpt))[:5]})"
        )
    tensors, variant, unused = haiku_to_torch(path, params)
    if unused:
        print(f"{path}: note: {len(unused)} Haiku params not used by the torch model: "
              + ", ".join(unused[:8]) + (" ..." if len(unused) > 8 else ""), file=sys.stderr)
    state = ckpt.get("state")
    if isinstance(state, dict) and state:
        print(f"{path}: note: Haiku state ignored (TAPIR keeps none): {sorted(state)[:5]}",
              file=sys.stderr)
    return tensors, variant


def convert(src, dst):
    with open(src, "rb") as f:
        magic = f.read(len(NPY_MAGIC))
    tensors, variant = load_haiku(src) if magic == NPY_MAGIC else load_torch(src)
    params = sum(v.numel() for v in tensors.values())
    save_file(tensors, dst, metadata={"source": os.path.basename(src), "variant": variant})
    return variant, len(tensors), params


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="tapnet .pt state_dict or Haiku .npy checkpoint")
    ap.add_argument("out")
    args = ap.parse_args()
    try:
        variant, count, params = convert(args.checkpoint, args.out)
    except ConversionError as e:
        sys.exit(str(e))
    print(f"{args.out}: {variant}, {count} tensors, {params:,} parameters")


if __name__ == "__main__":
    main()
