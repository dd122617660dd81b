"""Fast CPU inference for a trained verifier: its network exported to ONNX and quantised to int8.

Why: the int8 kernels of ONNX Runtime keep the verifier within its per-frame budget on a CPU where the frozen
TorchScript graph and the float32 kernels do not (``pdnav bench verifier --backend int8|torch`` times both; the
figures are in ``results/verifier.json`` and the README). Quantisation is static (activation ranges calibrated
once on training crops, per-channel weights), so the file is self-contained and needs no data at run time.
Operator format (QLinearConv etc.) rather than QDQ: the same logits, and faster. Weights are quantised to 7 bits
(``reduce_range``): on x86 without VNNI, MLAS's fast u8s8 kernels add pairs of u8 x s8 products in 16 bits,
which 8-bit weights can saturate and 7-bit weights cannot, so the fast kernels are exact there as well (exports
made before this record no bit width and count as 8-bit: :func:`int8_is_fast` decides for those).

The ``.int8.onnx`` file lives next to its ``.pt`` weights and records a digest of the weights it was made from;
a file whose digest does not match its weights is stale and is not used.
"""

from __future__ import annotations

import hashlib
import platform
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from pdnav_core.errors import DataNotFoundError, ModelFormatError
from pdnav_core.verifier.network import INPUT_SIZE, VerifierNet

INT8_SUFFIX = ".int8.onnx"
DIGEST_KEY = "pdnav_weights_sha256"
BITS_KEY = "pdnav_weight_bits"
CALIBRATION_BATCH = 50


def weights_digest(net: VerifierNet) -> str:
    """sha256 over the network's parameter names, shapes and values (not its metadata)."""
    h = hashlib.sha256()
    for name, tensor in sorted(net.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}\n".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def int8_is_fast(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool:
    """Whether ONNX Runtime's int8 kernels beat the float graph here for an export with 8-bit weights: on x86 only
    with VNNI dot products (``avx512_vnni`` or ``avx_vnni``). Without VNNI, MLAS's fast u8s8 path saturates 16-bit
    sums of 8-bit weights, and the exact mode that :class:`OnnxRunner` turns on is not faster than TorchScript
    (``pdnav bench verifier --backend`` compares them). Other architectures (Arm dot-product kernels) count as
    fast."""
    if platform.machine().lower() not in ("x86_64", "amd64", "i386", "i686"):
        return True
    try:
        flags = {f for line in cpuinfo.read_text().splitlines() if line.startswith("flags") for f in line.split()}
    except OSError:
        return False
    return bool(flags & {"avx512_vnni", "avx_vnni"})


def int8_path(weights: Path) -> Path:
    """``verifier.pt`` -> ``verifier.int8.onnx``."""
    return weights.with_name(weights.stem + INT8_SUFFIX)


def export_int8(net: VerifierNet, calibration: np.ndarray, out: Path, weight_bits: int = 7) -> Path:
    """Export ``net`` to ONNX, quantise it to int8 calibrated on ``calibration`` crops ((n, 64, 64, 3) uint8), and
    write it to ``out`` with the weights' digest and bit width (7: weights in [-64, 63], see the module's
    docstring; 8: the full int8 range). Deterministic for the same weights and crops."""
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if weight_bits not in (7, 8):
        raise ModelFormatError(f"int8 export weight_bits must be 7 or 8, got {weight_bits}")
    crops = np.asarray(calibration)
    if crops.ndim != 4 or crops.shape[1:] != (INPUT_SIZE, INPUT_SIZE, 3) or len(crops) == 0:
        raise ModelFormatError(f"calibration crops must be (n, {INPUT_SIZE}, {INPUT_SIZE}, 3), got {crops.shape}")
    batches = [np.ascontiguousarray(crops[i:i + CALIBRATION_BATCH].transpose(0, 3, 1, 2), dtype=np.float32)
               for i in range(0, len(crops), CALIBRATION_BATCH)]

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._it = iter({"x": b} for b in batches)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._it, None)

    net = net.eval()
    with tempfile.TemporaryDirectory() as tmp:
        fp32, pre, q8 = Path(tmp, "fp32.onnx"), Path(tmp, "pre.onnx"), Path(tmp, "int8.onnx")
        with warnings.catch_warnings(), torch.inference_mode():
            warnings.simplefilter("ignore")  # tracer warnings: the padding sizes are constant at 64x64
            torch.onnx.export(net, (torch.zeros(2, 3, INPUT_SIZE, INPUT_SIZE),), str(fp32), input_names=["x"],
                              output_names=["logit"], dynamic_axes={"x": {0: "n"}, "logit": {0: "n"}},
                              opset_version=17, dynamo=False)
        quant_pre_process(str(fp32), str(pre))
        quantize_static(str(pre), str(q8), Reader(), quant_format=QuantFormat.QOperator, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        reduce_range=weight_bits == 7)
        model = onnx.load(str(q8))
    for key, value in ((DIGEST_KEY, weights_digest(net)), (BITS_KEY, str(weight_bits))):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = out.with_name(out.name + ".tmp")
    onnx.save(model, str(tmp_out))
    tmp_out.replace(out)
    return out


class OnnxRunner:
    """An int8 verifier network in ONNX Runtime: ``runner(x)`` maps (n, 3, 64, 64) float32 RGB 0..255 to (n,) logits.

    Threads do not spin while idle, so the other pipeline stages sharing the cores keep them.
    """

    def __init__(self, path: Path, threads: int = 1) -> None:
        import onnxruntime as ort

        if not path.is_file():
            raise DataNotFoundError(f"int8 verifier model not found: {path}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = max(int(threads), 1)
        opts.inter_op_num_threads = 1
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        # Without VNNI (AVX2-only x86 CPUs), MLAS's fast u8s8 kernels saturate 16-bit sums of 8-bit weights and the
        # logits drift from the network's; this makes them exact (older 8-bit exports) at a cost there, and changes
        # nothing on VNNI CPUs or for 7-bit weights (the same logits either way, measured).
        opts.add_session_config_entry("session.x64quantprecision", "1")
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for bad files
            raise ModelFormatError(f"cannot load int8 verifier model {path}: {exc}") from exc
        self.path = path
        props = self.session.get_modelmeta().custom_metadata_map
        self.digest = props.get(DIGEST_KEY, "")
        self.weight_bits = int(props.get(BITS_KEY, "8"))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.session.run(None, {"x": np.ascontiguousarray(x, dtype=np.float32)})[0].reshape(-1)
