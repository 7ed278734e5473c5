"""onnxruntime session settings and execution providers for small boards.

The defaults suit one frame at a time on a 2-core board (figures in benchmarks/README.md):
two intra-op threads, which cut the latency of one frame; one inter-op thread and
sequential execution (the graph is a chain, so parallel execution only adds scheduling);
the memory arena on (it reuses the activation buffers from frame to frame); and thread
spinning off: between frames, spinning threads burn the cores that the rest of the
board's software needs. For folders, siwnet-infer runs a frame per core on one intra-op
thread each instead (batch/pipeline.py).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import onnxruntime as ort

from siwnet import onnx_versions
from siwnet.model_contract import ModelContractError

OPENVINO_PLUGIN_PACKAGE = "onnxruntime-ep-openvino"
OPENVINO_PLUGIN_MODULE = "onnxruntime_ep_openvino"
OPENVINO_EP = "OpenVINOExecutionProvider"
# Short names accepted by --provider; any full provider name onnxruntime lists works too.
PROVIDER_ALIASES = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
    "dnnl": "DnnlExecutionProvider",
    "xnnpack": "XnnpackExecutionProvider",
    "acl": "ACLExecutionProvider",
    "armnn": "ArmNNExecutionProvider",
    "rknpu": "RknpuExecutionProvider",
    "qnn": "QNNExecutionProvider",
    "openvino": OPENVINO_EP,
}


LOG_FATAL_ONLY = 4  # onnxruntime severities: 0 verbose, 1 info, 2 warning, 3 error, 4 fatal


class ProviderError(ValueError):
    """An execution provider that cannot be used here; the message says how to get it."""


class OnnxruntimeTooOldError(ModelContractError):
    """The model's IR version or opset is newer than this onnxruntime opens; says what to upgrade to."""


@dataclass(frozen=True)
class SessionSettings:
    intra_op_threads: int = 2
    inter_op_threads: int = 1
    sequential: bool = True
    spinning: bool = False
    memory_arena: bool = True
    profile_prefix: str | None = None  # onnxruntime writes its trace to <prefix>_<time>.json
    # False runs every node as its own kernel, unfused: a QDQ graph then computes the arithmetic
    # its quantisation defines (dequantise, float operator), the reference for its int8 kernels.
    optimize: bool = True

    def session_options(self) -> ort.SessionOptions:
        options = ort.SessionOptions()
        options.intra_op_num_threads = self.intra_op_threads
        options.inter_op_num_threads = self.inter_op_threads
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL if self.sequential else ort.ExecutionMode.ORT_PARALLEL
        options.graph_optimization_level = (
            ort.GraphOptimizationLevel.ORT_ENABLE_ALL if self.optimize else ort.GraphOptimizationLevel.ORT_DISABLE_ALL
        )
        options.enable_cpu_mem_arena = self.memory_arena
        spin = "1" if self.spinning else "0"
        options.add_session_config_entry("session.intra_op.allow_spinning", spin)
        options.add_session_config_entry("session.inter_op.allow_spinning", spin)
        # Fatal only: every error onnxruntime logs also comes back as an exception, which the
        # caller turns into one line; its own multi-line, coloured log would follow that line.
        options.log_severity_level = LOG_FATAL_ONLY
        if self.profile_prefix:
            options.enable_profiling = True
            options.profile_file_prefix = self.profile_prefix
        return options


def resolve_provider(provider: str) -> str:
    """Full onnxruntime provider name for a short name ("cpu", "openvino") or a full one."""
    name = PROVIDER_ALIASES.get(provider.lower(), provider)
    if name == OPENVINO_EP:
        return name
    available = ort.get_available_providers()
    if name not in available:
        raise ProviderError(
            f"execution provider {provider!r} is not available in this onnxruntime "
            f"(available: {', '.join(available)}; openvino works through the {OPENVINO_PLUGIN_PACKAGE} plugin)"
        )
    return name


def open_session(
    model: str | Path | bytes,
    settings: SessionSettings = SessionSettings(),
    provider: str = "cpu",
    source_name: str | None = None,
) -> ort.InferenceSession:
    """An InferenceSession of a model file (or serialised model) on the chosen provider.

    ProviderError when the provider is unavailable. This is the project's one place that
    opens onnxruntime sessions, so every model runs with the same settings.

    Errors from onnxruntime for the file itself (not ONNX, unsupported operators) are
    left to the caller, which knows how to name the file. source_name: the file that serialised bytes
    came from, for the messages.
    """
    source = model if isinstance(model, bytes) else str(model)
    # The process-wide logger speaks before a session's own exists (e.g. for a provider).
    ort.set_default_logger_severity(LOG_FATAL_ONLY)
    name = resolve_provider(provider)
    options = settings.session_options()
    if name == OPENVINO_EP:
        devices = _openvino_devices()  # first: it says which onnxruntime lacks plugin providers
        options.add_provider_for_devices(devices, {})
        return ort.InferenceSession(source, sess_options=options)
    providers = [name] if name == "CPUExecutionProvider" else [name, "CPUExecutionProvider"]
    try:
        return ort.InferenceSession(source, sess_options=options, providers=providers)
    except Exception:  # onnxruntime's own exception types
        _refuse_if_too_new(model, source_name)
        raise


def _refuse_if_too_new(model: str | Path | bytes, source_name: str | None = None) -> None:
    """OnnxruntimeTooOldError, in one line, when the model that failed to load is stamped with an
    IR version or opset newer than this onnxruntime release opens; nothing for any other failure."""
    release = onnx_versions.release_of(ort.__version__)
    try:
        versions = onnx_versions.read_versions(model)
    except (OSError, onnx_versions.ModelFileError):
        return  # onnxruntime's own error says more
    if release is None or onnx_versions.release_opens(release, versions) is not False:
        return
    oldest = onnx_versions.oldest_release(versions)
    name = source_name or ("model" if isinstance(model, bytes) else str(model))
    if oldest is None:
        upgrade = "no onnxruntime release known to this siwnet opens it; re-export the model"
    else:
        oldest_text = f"{oldest[0]}.{oldest[1]}"
        upgrade = f"the oldest that opens it is {oldest_text}: pip install -U 'onnxruntime>={oldest_text}'"
    raise OnnxruntimeTooOldError(
        f"{name}: {versions.describe()} is newer than onnxruntime {ort.__version__} opens; {upgrade}"
    ) from None


_registered_plugins: set[str] = set()


def _openvino_devices() -> list[Any]:
    """The OpenVINO plugin's CPU devices, registering the plugin library once per process."""
    if not hasattr(ort, "register_execution_provider_library"):
        raise ProviderError(
            f"provider 'openvino' needs onnxruntime >= 1.23 (plugin execution providers); "
            f"this is {ort.__version__}: pip install -U onnxruntime {OPENVINO_PLUGIN_PACKAGE}"
        )
    try:
        plugin = importlib.import_module(OPENVINO_PLUGIN_MODULE)
    except ImportError:
        raise ProviderError(
            f"provider 'openvino' needs the OpenVINO plugin for onnxruntime, which is not installed: "
            f"pip install {OPENVINO_PLUGIN_PACKAGE}"
        ) from None
    ep_name = plugin.get_ep_name() if hasattr(plugin, "get_ep_name") else OPENVINO_EP
    if ep_name not in _registered_plugins:
        try:
            ort.register_execution_provider_library(ep_name, plugin.get_library_path())
        except Exception as error:  # onnxruntime raises its own exception types here
            raise ProviderError(
                f"the OpenVINO plugin could not be loaded into onnxruntime {ort.__version__} ({error}); "
                f"reinstall a matching pair: pip install -U onnxruntime {OPENVINO_PLUGIN_PACKAGE}"
            ) from None
        _registered_plugins.add(ep_name)
    devices = [d for d in ort.get_ep_devices() if d.ep_name == ep_name]
    cpu = [d for d in devices if d.device.type == ort.OrtHardwareDeviceType.CPU]
    if not (cpu or devices):
        raise ProviderError("the OpenVINO plugin is installed but found no device it can run on")
    return cpu[:1] or devices[:1]
