"""Validated settings: the base of every schema section and the one formatter of their errors.

Every pydantic schema of the package -- the configuration's sections, the estimator's and
the controller's settings (the same classes), a command's payload -- reports bad input the
same way: one line per error naming the field, the value given and the allowed range.
Pydantic only, so the configuration stays light to import.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError


class ConfigError(ValueError):
    """Bad configuration; the message names the field, the value and the allowed range."""


class Section(BaseModel):
    """A schema section: unknown keys are errors, nothing is coerced or clamped."""

    # strict: no coercion (true is not 1.0, "0.03" is not a number); an int is still a float
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)


def field_info(loc: tuple, root: Any) -> Any:
    """The pydantic FieldInfo at ``loc`` in the model class ``root``, or None."""
    model: Any = root
    info = None
    for part in loc:
        if isinstance(part, int) or model is None:
            continue
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return None
        info = fields[part]
        ann = info.annotation
        model = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
        if model is None:
            args = getattr(ann, "__args__", ())
            model = next((a for a in args if isinstance(a, type) and issubclass(a, BaseModel)), None)
    return info


def allowed_range(info: Any) -> str:
    """'[lo, hi]' style description of a field's bounds from its metadata."""
    if info is None:
        return ""
    lo = hi = None
    lo_inc = hi_inc = True
    for m in info.metadata:
        for attr, inc in (("ge", True), ("gt", False)):
            if getattr(m, attr, None) is not None:
                lo, lo_inc = getattr(m, attr), inc
        for attr, inc in (("le", True), ("lt", False)):
            if getattr(m, attr, None) is not None:
                hi, hi_inc = getattr(m, attr), inc
    if lo is None and hi is None:
        # a Literal, or an optional one (unset: a default chosen elsewhere)
        for ann in (info.annotation, *getattr(info.annotation, "__args__", ())):
            if getattr(ann, "__origin__", None) is Literal:
                return "one of: " + ", ".join(repr(a) for a in ann.__args__)
        return ""
    left = ("[" if lo_inc else "(") + (str(lo) if lo is not None else "-inf")
    right = (str(hi) if hi is not None else "inf") + ("]" if hi_inc else ")")
    return f"{left}, {right}"


def format_validation_error(err: ValidationError, source: str = "", model: Any = None, prefix: str = "") -> str:
    """One line per error: 'section.field = value: message; allowed range [lo, hi] (unit)'.

    ``model``: the validated class (its fields' ranges and descriptions); ``prefix``: the
    name of its section, put in front of each field (``estimator`` for the filter's
    settings validated on their own); ``source``: the file, in front of the whole message."""
    lines = []
    for e in err.errors():
        loc = tuple(e.get("loc", ()))
        name = ".".join(str(p) for p in (prefix, *loc) if p != "") or "<root>"
        info = field_info(loc, model)
        rng = allowed_range(info)
        desc = getattr(info, "description", None) or ""
        if e.get("type") == "extra_forbidden":
            line = f"{name}: unknown key (got {e.get('input')!r})"
        elif e.get("type") == "value_error" and isinstance(e.get("input"), dict):
            # a cross-field rule: its own message names the fields; the section's whole input
            # in front of it would bury that
            msg = str(e.get("msg", ""))
            line = msg[len("Value error, ") :] if msg.startswith("Value error, ") else msg
            if loc or prefix:
                line = f"{name}: {line}"
        else:
            line = f"{name} = {e.get('input')!r}: {e.get('msg')}"
            if rng:
                line += f"; allowed {rng}" if rng.startswith("one of") else f"; allowed range {rng}"
            if desc:
                line += f" ({desc})"
        lines.append(line)
    head = f"{source}: " if source else ""
    return head + "; ".join(lines)


def validated(cls: Any, data: Any, prefix: str = "", source: str = "") -> Any:
    """``cls.model_validate(data)``; a ConfigError (a ValueError) in the one format otherwise."""
    try:
        return cls.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, source, model=cls, prefix=prefix)) from None
