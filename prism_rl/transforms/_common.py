"""Helpers shared by the PRISM transforms: reset masks, key/spec checks, lazily sized state."""

from __future__ import annotations

import copy
import weakref
from collections.abc import Sequence

import math

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite, TensorSpec
from torchrl.envs.transforms import Transform

__all__ = ["BACKENDS", "StatefulTransform", "check_positive", "encoder_due", "format_key", "numpy_view"]

#: ``backend=`` of the PRISM transforms: ``"auto"`` runs the compiled CPU kernels
#: (:mod:`prism_rl.transforms._kernels`) when the state is a float32 / float64 CPU tensor and the
#: torch code otherwise; ``"torch"`` always the torch code; ``"numba"`` always the kernels (an error
#: where they cannot run).
BACKENDS = ("auto", "torch", "numba")
_KERNEL_DTYPES = (torch.float32, torch.float64)


def numpy_view(x: torch.Tensor) -> np.ndarray:
    """The CPU tensor ``x`` as a numpy array sharing its memory."""
    return (x.detach() if x.requires_grad else x).numpy()


def format_key(key: NestedKey) -> str:
    """``("agents", "position")`` -> ``'("agents", "position")'``; ``"obs"`` -> ``'"obs"'``."""
    key = unravel_key(key)
    if isinstance(key, tuple):
        return "(" + ", ".join(f'"{k}"' for k in key) + ")"
    return f'"{key}"'


def encoder_due(steps: torch.Tensor, T: int, every: int) -> torch.Tensor:
    """``[*B]`` bool: the envs whose encoder runs at this step (:class:`~prism_rl.transforms.StyleEncoder`'s
    schedule): ``steps`` ``[*B]`` counts the steps since each env's reset (0 on the reset frame, so
    ``steps + 1`` frames exist); due at ``steps >= T - 1`` with ``(steps - (T - 1)) % every == 0``,
    i.e. first once ``T`` frames exist, then every ``every`` steps."""
    return (steps >= T - 1) & ((steps - (T - 1)) % every == 0)


class StatefulTransform(Transform):
    """Base of the PRISM transforms: per-env state in registered buffers sized on first use.

    Subclasses list their state in ``_state_names`` (registered as non-persistent buffers, ``None``
    until the first reset or step tells the batch shape), implement ``_allocate(data)``,
    ``_clear(mask)`` (``mask`` ``[*B]`` bool: the envs whose episode restarts) and
    ``_update(data, reset_mask)`` (``reset_mask`` None on a step, ``[*B]`` on a reset: only those
    envs take in the reset frame), and describe their inputs by role in ``_roles()``.
    ``_float_state`` names the float state buffer that decides the backend (:meth:`_kernels`); on
    the kernel path the kernels restart the reset envs themselves and ``_clear`` is not called.

    Copies: ``clone()`` (what TorchRL calls when a transform is attached again, e.g. a sliced
    ``Compose``) and ``copy.deepcopy`` give an independent transform with **its state copied**: it
    continues from the same per-env history, and stepping it never changes the original (nor the
    other way round). Neither copies the parent env: a clone has no parent, a deep copy has the
    copy of the env when the env itself is being deep-copied, and none otherwise. Modules (the
    frozen encoder of :class:`~prism_rl.transforms.StyleEncoder`) are shared by ``clone()`` and
    copied by ``deepcopy``.

    Attached to an env, the transform checks its keys against the env's specs
    (``transform_observation_spec``): a ``reset_key`` must be one of the parent env's reset keys.
    """

    _state_names: tuple[str, ...] = ()
    _float_state: str = ""

    def __init__(self, in_keys: Sequence[NestedKey], out_keys: Sequence[NestedKey], reset_key,
                 backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(
                f"{type(self).__name__}: backend={backend!r} unknown; allowed: {', '.join(BACKENDS)}")
        self.backend = backend
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        for name in self._state_names:
            self.register_buffer(name, None, persistent=False)
        self._batch_shape: torch.Size | None = None
        self._user_reset_key = unravel_key(reset_key) if reset_key is not None else None

    # ------------------------------------------------------------------------ copies
    def _drop_views(self) -> None:
        for name in ("_np_ptrs", "_np_state", "_num_rows"):
            self.__dict__.pop(name, None)

    def clone(self):
        """An independent copy without parent (state copied, see the class docstring)."""
        new = super().clone()
        for name in self._state_names:
            value = new._buffers.get(name)
            if value is not None:
                new._buffers[name] = value.clone()
        new._drop_views()
        return new

    def __deepcopy__(self, memo):
        new = type(self).__new__(type(self))
        memo[id(self)] = new
        state = {k: v for k, v in self.__dict__.items() if k not in ("_np_ptrs", "_np_state", "_num_rows")}
        container = state.pop("_container", None)
        container = container() if isinstance(container, weakref.ref) else container
        state.pop("_parent", None)
        new.__dict__.update(copy.deepcopy(state, memo))
        # the parent env is not copied: the env's copy when it is the one being deep-copied, else none
        copied = memo.get(id(container)) if container is not None else None
        new.__dict__["_container"] = weakref.ref(copied) if copied is not None else None
        new.__dict__["_parent"] = None
        return new

    # ----------------------------------------------------------------- roles, keys, checks
    def _check_reset_key(self) -> None:
        """A ``reset_key`` given by the user must be one of the parent env's reset keys (otherwise no
        partial reset would find it, and every reset would clear every env)."""
        if self._user_reset_key is None:
            return
        parent = self.parent
        if parent is None:
            return
        allowed = [unravel_key(k) for k in parent.reset_keys]
        if self._user_reset_key not in allowed:
            raise ValueError(
                f"{type(self).__name__}: reset_key={format_key(self._user_reset_key)} is not a reset key of "
                f"the env (its reset keys: {', '.join(map(format_key, allowed)) or 'none'}); pass one of "
                "them, or reset_key=None to read them all")

    def _roles(self) -> dict[str, NestedKey]:
        """``{constructor argument name: key}`` of every input (for error messages)."""
        raise NotImplementedError

    def _get(self, data: TensorDictBase, role: str) -> torch.Tensor:
        key = self._roles()[role]
        value = data.get(key, None)
        if value is None:
            raise KeyError(
                f"{type(self).__name__}: {role}={format_key(key)} not found in the tensordict "
                f"(keys present: {sorted(map(format_key, data.keys(True, True)))}); pass the key "
                f"your env uses as {role}=..."
            )
        return value

    def _observation_leaf(self, observation_spec: Composite, role: str) -> TensorSpec:
        key = self._roles()[role]
        try:
            return observation_spec[key]
        except KeyError:
            raise KeyError(
                f"{type(self).__name__}: {role}={format_key(key)} is not in the env's observation "
                f"spec (observation keys: "
                f"{sorted(map(format_key, observation_spec.keys(True, True)))}); pass the key your "
                f"env uses as {role}=..."
            ) from None

    # ------------------------------------------------------------------------ state
    def _use_kernels(self, state: torch.Tensor) -> bool:
        """Whether this update runs the compiled kernels on ``state`` (a float state tensor)."""
        if self.backend == "torch":
            return False
        ok = state.device.type == "cpu" and state.dtype in _KERNEL_DTYPES
        if not ok and self.backend == "numba":
            raise ValueError(
                f"{type(self).__name__}: backend='numba' runs on float32 / float64 CPU tensors only, "
                f"the state is {state.dtype} on {state.device}; use backend='auto' or 'torch'")
        return ok

    def _kernels(self) -> bool:
        """Whether this update runs the compiled kernels (decided on ``_float_state``)."""
        return self._use_kernels(getattr(self, self._float_state))

    # The kernel path works on numpy views (shared memory) and allocates its outputs with numpy:
    # next to a simulator step, every torch call costs a few times its cost in a tight loop, so
    # that path keeps to one kernel call and a handful of numpy operations.
    def _rows(self, x: torch.Tensor, dtype: torch.dtype | None = None) -> np.ndarray:
        """The input ``x`` ``[*B, ...]`` as a C-contiguous numpy array ``[N, ...]`` (a view when
        it is contiguous and already of ``dtype``)."""
        if dtype is not None and x.dtype != dtype:
            x = x.to(dtype)
        arr = numpy_view(x)
        return np.ascontiguousarray(arr.reshape((self._num_rows,) + arr.shape[len(self._batch_shape):]))

    def _state_numpy(self) -> dict[str, np.ndarray]:
        """``{name: [N, ...] numpy view}`` of the state buffers (rebuilt when a buffer is replaced,
        e.g. by ``.to()``)."""
        ptrs = tuple(getattr(self, k).data_ptr() for k in self._state_names)
        if self.__dict__.get("_np_ptrs") != ptrs:
            for k in self._state_names:  # the kernels write through these views: no copies
                if not getattr(self, k).is_contiguous():
                    setattr(self, k, getattr(self, k).contiguous())
            ptrs = tuple(getattr(self, k).data_ptr() for k in self._state_names)
            nb = len(self._batch_shape)
            self._num_rows = math.prod(self._batch_shape)
            self._np_state = {k: numpy_view(v).reshape((self._num_rows,) + v.shape[nb:])
                              for k in self._state_names if (v := getattr(self, k)).shape[:nb] == self._batch_shape}
            self._np_ptrs = ptrs
        return self._np_state

    def _output(self, arr: np.ndarray) -> torch.Tensor:
        """A new tensor ``[*B, ...]`` on the numpy array ``arr`` ``[N, ...]`` (shares its memory)."""
        return torch.from_numpy(arr.reshape(tuple(self._batch_shape) + arr.shape[1:]))

    def _ensure_state(self, data: TensorDictBase, batch_shape: torch.Size, full_reset: bool) -> None:
        if self._batch_shape is None or (full_reset and self._batch_shape != batch_shape):
            self._batch_shape = torch.Size(batch_shape)
            self._allocate(data)
            self.__dict__.pop("_np_ptrs", None)  # new state: new numpy views
        elif self._batch_shape != batch_shape:
            raise ValueError(
                f"{type(self).__name__}: batch shape changed from {list(self._batch_shape)} to "
                f"{list(batch_shape)} without a full reset"
            )

    def _allocate(self, data: TensorDictBase) -> None:
        raise NotImplementedError

    def _clear(self, mask: torch.Tensor) -> None:
        raise NotImplementedError

    def _batch_of(self, data: TensorDictBase) -> torch.Size:
        raise NotImplementedError

    def _update(self, data: TensorDictBase, reset_mask: torch.Tensor | None) -> TensorDictBase:
        raise NotImplementedError

    # ---------------------------------------------------------------- torchrl hooks
    def _reset_mask(self, tensordict: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor:
        """``[*B]`` bool: which envs are being reset (all of them when no ``_reset`` entry)."""
        device = tensordict.device
        if self._user_reset_key is not None:
            reset_keys = [self._user_reset_key]
        elif self.parent is not None:
            reset_keys = list(self.parent.reset_keys)
        else:
            reset_keys = []
        mask = None
        for key in reset_keys:
            value = tensordict.get(key, None)
            if value is None:
                continue
            value = value.to(torch.bool)
            n = len(batch_shape)
            if value.ndim > n:
                value = value.reshape(*value.shape[:n], -1).any(-1)
            value = value.expand(batch_shape)
            mask = value if mask is None else mask | value
        if mask is None:
            mask = torch.ones(batch_shape, dtype=torch.bool, device=device)
        return mask

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        batch_shape = self._batch_of(next_tensordict)
        if self._batch_shape is None:
            # a step before any reset (e.g. a hand-made tensordict): start from empty state
            self._ensure_state(next_tensordict, batch_shape, full_reset=True)
            if not self._kernels():
                self._clear(torch.ones(batch_shape, dtype=torch.bool, device=self._device_of(next_tensordict)))
        else:
            self._ensure_state(next_tensordict, batch_shape, full_reset=False)
        return self._update(next_tensordict, None)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        batch_shape = self._batch_of(tensordict_reset)
        mask = self._reset_mask(tensordict, batch_shape).to(self._device_of(tensordict_reset))
        full = bool(mask.all())
        self._ensure_state(tensordict_reset, batch_shape, full_reset=full)
        if not self._kernels():
            self._clear(mask)
        return self._update(tensordict_reset, mask)

    def _reset_on_native_autoreset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._reset(tensordict, tensordict_reset)

    def _device_of(self, data: TensorDictBase) -> torch.device:
        if data.device is not None:
            return data.device
        for key in self._roles().values():  # the first input present (some may be absent on a step)
            value = data.get(key, None)
            if value is not None:
                return value.device
        return self._get(data, next(iter(self._roles()))).device

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            f"{type(self).__name__} is stateful (it keeps per-env history across steps): use it "
            "inside a TransformedEnv (env.append_transform(...)), not as a standalone module or a "
            "replay-buffer transform"
        )


def check_positive(owner: str, name: str, value, *, integer: bool = False, allow_inf: bool = False):
    """Raise ``ValueError`` unless ``value`` is a positive number (int when ``integer``)."""
    if integer:
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{owner}: {name} must be an int >= 1, got {value!r}")
        return value
    allowed = "a number > 0 (inf allowed)" if allow_inf else "a finite number > 0"
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be {allowed}, got {value!r}") from None
    if not number > 0 or (number == float("inf") and not allow_inf):
        raise ValueError(f"{owner}: {name} must be {allowed}, got {value!r}")
    return number
