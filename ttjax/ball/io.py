"""Ball-model files: JSON with the model structure, the parameters and where they came from.
`ttjax sysid` writes them; `ttjax ball --model` and the envs read them with `load_model`."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from ttjax.ball.params import validate
from ttjax.ball.state import INTEGRATORS, PARAM_RULES, TABLE_IMPACTS, BallModel, BallParams
from ttjax.ball.terms import FLIGHT_TERMS
from ttjax.errors import InputError, read_text
from ttjax.runs import atomic_write_text

FORMAT = "ttjax.ball/1"


def save_model(path, model: BallModel, params: BallParams, source: str = "") -> None:
    """Write `model` and `params` (validated first) as JSON, atomically."""
    validate(params)
    doc = {
        "format": FORMAT,
        "source": source,
        "model": {"flight_terms": list(model.flight_terms), "table_impact": model.table_impact,
                  "integrator": model.integrator, "dt_s": model.dt_s,
                  "max_impacts_per_step": model.max_impacts_per_step,
                  "post_contact_integrator": model.post_contact_integrator},
        "params": params.as_dict(),
    }
    atomic_write_text(path, json.dumps(doc, indent=2) + "\n")


def _line_finder(text: str):
    def line_of(field: str) -> int | None:
        key = field.split(".")[-1]
        m = re.search(r'"%s"\s*:' % re.escape(key), text)
        return text.count("\n", 0, m.start()) + 1 if m else None
    return line_of


def _number(value, field, file, line_of, *, vector3=False):
    ok_scalar = isinstance(value, (int, float)) and not isinstance(value, bool)
    if vector3:
        ok = isinstance(value, list) and len(value) == 3 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    else:
        ok = ok_scalar or (isinstance(value, list) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
    if not ok:
        want = "a list of 3 numbers" if vector3 else "a number"
        raise InputError(f"must be {want}, got {value!r}", file=file, line=line_of(field), field=field)
    return value


def model_from_spec(spec: str) -> tuple[BallModel, BallParams]:
    """(BallModel, BallParams) of an env's `ball_model` setting: 'isr' or 'gao' (the presets), else the
    path of a ball-model JSON (ttjax sysid's output)."""
    from ttjax.ball.params import gao_model, isr_model

    if spec == "isr":
        return isr_model()
    if spec == "gao":
        return gao_model()
    return load_model(spec)


def load_model(path) -> tuple[BallModel, BallParams]:
    """Read a ball-model file; any problem is an InputError naming the file, line and field."""
    file = str(path)
    text = read_text(path, what="ball-model file")
    try:
        doc = json.loads(text, parse_constant=lambda c: math.nan)
    except json.JSONDecodeError as err:
        raise InputError(f"not valid JSON: {err.msg} (column {err.colno})", file=file, line=err.lineno) from None
    line_of = _line_finder(text)

    def need(obj, key, where):
        if not isinstance(obj, dict) or key not in obj:
            raise InputError("missing", file=file, line=line_of(where.rsplit(".", 1)[0]) if "." in where else None,
                             field=where)
        return obj[key]

    if not isinstance(doc, dict):
        raise InputError("top level must be a JSON object", file=file, line=1)
    fmt = doc.get("format")
    if fmt != FORMAT:
        raise InputError(f"must be {FORMAT!r}, got {fmt!r}", file=file, line=line_of("format"), field="format")
    m = need(doc, "model", "model")
    terms = need(m, "flight_terms", "model.flight_terms")
    if not isinstance(terms, list) or not all(isinstance(t, str) for t in terms):
        raise InputError("must be a list of term names", file=file, line=line_of("flight_terms"),
                         field="model.flight_terms")
    unknown = [t for t in terms if t not in FLIGHT_TERMS]
    if unknown:
        raise InputError(f"unknown flight term(s) {unknown}; registered: {sorted(FLIGHT_TERMS)} "
                         "(import the module that registers them first)", file=file,
                         line=line_of("flight_terms"), field="model.flight_terms")
    impact = need(m, "table_impact", "model.table_impact")
    if impact not in TABLE_IMPACTS:
        raise InputError(f"must be one of {list(TABLE_IMPACTS)}, got {impact!r}", file=file,
                         line=line_of("table_impact"), field="model.table_impact")
    integrator = need(m, "integrator", "model.integrator")
    if integrator not in INTEGRATORS:
        raise InputError(f"must be one of {list(INTEGRATORS)}, got {integrator!r}", file=file,
                         line=line_of("integrator"), field="model.integrator")
    dt = _number(need(m, "dt_s", "model.dt_s"), "model.dt_s", file, line_of)
    if not isinstance(dt, (int, float)) or not (0 < dt < 1):
        raise InputError(f"must be a step in (0, 1) s, got {dt!r}", file=file, line=line_of("dt_s"),
                         field="model.dt_s")
    max_impacts = m.get("max_impacts_per_step", BallModel.max_impacts_per_step)
    if not isinstance(max_impacts, int) or isinstance(max_impacts, bool) or not 1 <= max_impacts <= 8:
        raise InputError(f"must be an integer in [1, 8], got {max_impacts!r}", file=file,
                         line=line_of("max_impacts_per_step"), field="model.max_impacts_per_step")
    post_contact = m.get("post_contact_integrator", BallModel.post_contact_integrator)
    if post_contact not in ("", *INTEGRATORS):
        raise InputError(f"must be \"\" (the integrator) or one of {list(INTEGRATORS)}, got {post_contact!r}",
                         file=file, line=line_of("post_contact_integrator"), field="model.post_contact_integrator")

    p = need(doc, "params", "params")
    if not isinstance(p, dict):
        raise InputError("must be an object", file=file, line=line_of("params"), field="params")
    unknown = sorted(set(p) - set(PARAM_RULES) - {"extra"})
    if unknown:
        raise InputError(f"unknown parameter(s) {unknown}", file=file, line=line_of(unknown[0]),
                         field=f"params.{unknown[0]}")
    values = {k: _number(need(p, k, f"params.{k}"), f"params.{k}", file, line_of,
                         vector3=(k == "wind_mps")) for k in PARAM_RULES}
    extra = p.get("extra", {})
    if not isinstance(extra, dict):
        raise InputError("must be an object of name: number(s)", file=file, line=line_of("extra"),
                         field="params.extra")
    extra = {k: _number(v, f"params.extra.{k}", file, line_of) for k, v in extra.items()}
    params = BallParams.make(extra=extra, **values)
    model = BallModel(flight_terms=tuple(terms), table_impact=impact, integrator=integrator,
                      dt_s=float(dt), max_impacts_per_step=max_impacts, post_contact_integrator=post_contact)
    validate(params, file=file, line_of=line_of)
    return model, params
