"""Classes a config selects by name: the laser models, the observation types, the action types.

A base class holds a :class:`Registry` and derives from :class:`Registered`; a subclass that sets
``name`` in its own body is registered under it when it is defined, so adding one is one class in
one module. A class without a ``name`` of its own (an intermediate base) is not selectable. The
same class defined again (a module imported twice) replaces itself; a different class may not
take a name that is already taken.
"""

from __future__ import annotations

from typing import Any, ClassVar


class Registry(dict[str, type]):
    """name → class, for one kind of thing (``kind`` names it in errors)."""

    def __init__(self, kind: str) -> None:
        super().__init__()
        self.kind = kind

    def add(self, name: object, cls: type) -> None:
        if not isinstance(name, str) or not name:
            raise ValueError(f"{cls.__qualname__}.name must be a non-empty string, got {name!r}")
        known = self.get(name)
        if known is not None and (known.__module__, known.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(
                f"{self.kind} name {name!r} of {cls.__module__}.{cls.__qualname__} is already taken by "
                f"{known.__module__}.{known.__qualname__}"
            )
        self[name] = cls

    def lookup(self, name: object, key: str) -> type:
        """The class registered as ``name``; a ``ValueError`` naming ``key`` and the names otherwise."""
        cls = self.get(name) if isinstance(name, str) else None
        if cls is None:
            raise ValueError(f"{key} must be one of {sorted(self)}, got {name!r}")
        return cls

    def section_defaults(self, default: str) -> dict[str, Any]:
        """A config section's defaults: ``type`` (``default``) and every class's own keys, which
        two classes may share only with one default."""
        out: dict[str, Any] = {"type": default}
        for cls in self.values():
            for key, value in cls.default_config().items():  # type: ignore[attr-defined]
                if key in out and out[key] != value:
                    raise ValueError(
                        f"{self.kind} key {key!r}: {cls.__name__} declares the default {value!r}, another {out[key]!r}"
                    )
                out[key] = value
        return out


class Registered:
    """Base of the classes a :class:`Registry` holds: defining a subclass with a ``name`` of its
    own registers it in the ``registry`` it inherits."""

    registry: ClassVar[Registry]
    name: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:
            cls.registry.add(cls.__dict__["name"], cls)
