"""The firmware mailbox, defined once: the header's struct, the emulator's and the host's offsets.

``rled_entry.h`` declares ``rled_mailbox_t``, the struct the sampling loop (or the emulator, or
the host reference build) fills before calling ``rled_target_init``/``rled_target_step`` and
reads afterwards. Its fields are listed here, in order, with their C types; the header's struct
body is generated from :data:`MAILBOX` (:meth:`MailboxLayout.c_fields`), and
:class:`codegen.mcu.emulator.Emulator` and :class:`codegen.mcu.host.HostReference` take their
byte offsets from the same object (:meth:`MailboxLayout.offsets`).
"""

from __future__ import annotations

from dataclasses import dataclass

REAL = "casadi_real"
INT = "int"
INT_BYTES = 4
"""``sizeof(int)`` on every target and host rled builds for (ILP32 Cortex-M, LP64 hosts)."""


@dataclass(frozen=True)
class MailboxField:
    """One field of ``rled_mailbox_t``.

    ``c_type`` is :data:`REAL`, :data:`INT` or an API struct (``@PREFIX@_meas``, a template
    placeholder); ``vectors`` is how many n-vectors of casadi_real it holds (0: one scalar of
    ``c_type``; 1 without a struct: declared ``casadi_real name[@UPREFIX@_N]``); ``parts`` names
    the vectors of a struct in order; ``comment`` is the header's comment.
    """

    name: str
    c_type: str
    vectors: int
    comment: str
    parts: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.vectors == 0 and self.c_type not in (REAL, INT):
            raise ValueError(f"mailbox field {self.name!r}: a scalar must be {REAL} or {INT}, got {self.c_type!r}")
        if self.c_type == INT and self.vectors:
            raise ValueError(f"mailbox field {self.name!r}: int fields are scalars, got {self.vectors} vectors")
        if self.parts and len(self.parts) != self.vectors:
            raise ValueError(f"mailbox field {self.name!r}: {len(self.parts)} parts for {self.vectors} vectors")

    def size(self, n: int, real_bytes: int) -> int:
        """Bytes of the field for n joints and casadi_real of ``real_bytes``."""
        if self.c_type == INT:
            return INT_BYTES
        return (self.vectors * n if self.vectors else 1) * real_bytes

    def alignment(self, real_bytes: int) -> int:
        """Alignment of the field's C type."""
        return INT_BYTES if self.c_type == INT else real_bytes

    def declaration(self) -> str:
        """The field's declaration in the header template (with its placeholders)."""
        if self.vectors == 1 and self.c_type == REAL:
            return f"{REAL} {self.name}[@UPREFIX@_N];"
        return f"{self.c_type} {self.name};"


COMMENT_COLUMN = 40
"""Column of the comments in the header's struct body, counted in the template's text."""


@dataclass(frozen=True)
class MailboxLayout:
    """The fields of ``rled_mailbox_t`` in order (C lays them out in declaration order)."""

    fields: tuple[MailboxField, ...]

    def __post_init__(self) -> None:
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"mailbox fields must have distinct names, got {names}")

    def field(self, name: str) -> MailboxField:
        """The field ``name`` (KeyError listing the fields)."""
        for f in self.fields:
            if f.name == name:
                return f
        raise KeyError(f"the mailbox has no field {name!r}; its fields are {[f.name for f in self.fields]}")

    def offsets(self, n: int, real_bytes: int) -> dict[str, int]:
        """name -> byte offset of each field for n joints and casadi_real of ``real_bytes`` (4 or 8)."""
        if real_bytes not in (4, 8):
            raise ValueError(f"casadi_real has 4 (float) or 8 (double) bytes, got {real_bytes}")
        out, at = {}, 0
        for f in self.fields:
            align = f.alignment(real_bytes)
            at = -(-at // align) * align
            out[f.name] = at
            at += f.size(n, real_bytes)
        return out

    def size(self, n: int, real_bytes: int) -> int:
        """``sizeof(rled_mailbox_t)``: the end of the last field, padded to the largest alignment."""
        last = self.fields[-1]
        end = self.offsets(n, real_bytes)[last.name] + last.size(n, real_bytes)
        align = max(f.alignment(real_bytes) for f in self.fields)
        return -(-end // align) * align

    def c_fields(self) -> str:
        """The struct body of the header template (placeholders unfilled), one field a line."""
        return "\n".join(f"  {f.declaration()}".ljust(COMMENT_COLUMN) + f"/* {f.comment} */" for f in self.fields)


MAILBOX = MailboxLayout(
    (
        MailboxField("meas", "@PREFIX@_meas", 3, "q, dq, I", parts=("q", "dq", "I")),
        MailboxField("ref", "@PREFIX@_ref", 4, "qd, dqd, ddqd, dddqd", parts=("qd", "dqd", "ddqd", "dddqd")),
        MailboxField("dt", REAL, 0, "control period [s]"),
        MailboxField("u", REAL, 1, "voltages written by the step"),
        MailboxField("q0", REAL, 1, "initial position, for init"),
        MailboxField("qd0", REAL, 1, "initial desired position, for init"),
        MailboxField("rc", INT, 0, "return code of the last call"),
    )
)
"""The mailbox of every rled firmware image."""


__all__ = ["COMMENT_COLUMN", "MAILBOX", "MailboxField", "MailboxLayout"]
