"""``parameters.json`` and ``truth_parameters.json``: every estimated quantity that is not a path state.

Formats spec section 3.  Names are ``<id>.<quantity>`` as in the scene file,
values and covariances in the units of the name.  A quantity the data cannot
determine has ``sigma`` null and a ``reason`` (:mod:`lt_graph.graph.determinacy`).
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from ..errors import InputError, existing_file
from .atomic import write_text

FORMAT = "lt-graph parameters v1"


from ..types import ParameterEstimate, ParameterSet  # noqa: E402 (the data types, re-exported)


def _plain(value):
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()] if value.ndim else _plain(value.item())
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    value = float(value)
    return value if math.isfinite(value) else None


def parameters_to_json(parameters: ParameterSet) -> str:
    entries = []
    for p in parameters.parameters:
        entry = {"name": p.name, "value": _plain(p.value)}
        if p.sigma is not None or p.reason is not None:
            entry["sigma"] = _plain(p.sigma)
        if p.covariance is not None:
            entry["covariance"] = _plain(p.covariance)
        if p.reason is not None:
            entry["reason"] = p.reason
        entries.append(entry)
    document = {"format": FORMAT, "parameters": entries}
    if parameters.rms_whitened is not None:
        document["residuals"] = {"rms_whitened": parameters.rms_whitened, "count": parameters.residual_count}
    document.update(parameters.extra)
    return json.dumps(document, indent=1) + "\n"


def write_parameters(path: str | os.PathLike, parameters: ParameterSet) -> None:
    write_text(path, parameters_to_json(parameters))


def _number_or_list(value, source: str, key: str, allow_null: bool):
    if value is None and allow_null:
        return None
    if isinstance(value, list):
        items = [_number_or_list(v, source, f"{key}[{i}]", allow_null) for i, v in enumerate(value)]
        return np.array([math.nan if v is None else v for v in items], dtype=float)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(source, f"expected a finite number, got {value!r}", key=key)
    return float(value)


def read_parameters(path: str | os.PathLike) -> ParameterSet:
    source = str(path)
    p = existing_file(path, "parameters file")
    try:
        document = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise InputError(source, f"not valid JSON: {err.msg}", err.lineno) from None
    except UnicodeDecodeError:
        raise InputError(source, "the file is not UTF-8 text") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise InputError(source, f"expected '{FORMAT}'", key="format")
    entries = document.get("parameters")
    if not isinstance(entries, list):
        raise InputError(source, "expected a list", key="parameters")
    out = []
    for i, entry in enumerate(entries):
        key = f"parameters[{i}]"
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            raise InputError(source, "expected an object with a 'name'", key=key)
        if "value" not in entry:
            raise InputError(source, "missing required key", key=f"{key}.value")
        value = _number_or_list(entry["value"], source, f"{key}.value", allow_null=False)
        sigma = _number_or_list(entry.get("sigma"), source, f"{key}.sigma", allow_null=True)
        covariance = entry.get("covariance")
        if covariance is not None:
            covariance = np.array(
                [_number_or_list(row, source, f"{key}.covariance", allow_null=False) for row in covariance]
            )
        out.append(ParameterEstimate(entry["name"], value, sigma, covariance, entry.get("reason")))
    residuals = document.get("residuals") or {}
    extra = {k: v for k, v in document.items() if k not in ("format", "parameters", "residuals")}
    return ParameterSet(tuple(out), residuals.get("rms_whitened"), residuals.get("count"), extra)
