"""The firmware mailbox is defined once (``rled.codegen.mcu.mailbox``): the header's struct is
generated from it, and the emulator's and the host's offsets are read from it.

The oracle is the C compiler: the struct body the header gets, compiled with the API's meas/ref
structs, reports its own ``offsetof`` and ``sizeof``, which must equal the layout's offsets.
"""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from rled.codegen.capi import TEMPLATE_DIR, fill_placeholders
from rled.codegen.mcu.mailbox import MAILBOX

PROGRAM = """
#include <stddef.h>
#include <stdio.h>
typedef {real} casadi_real;
#define ARM_N {n}
typedef struct {{ casadi_real q[ARM_N]; casadi_real dq[ARM_N]; casadi_real I[ARM_N]; }} arm_meas;
typedef struct {{ casadi_real qd[ARM_N]; casadi_real dqd[ARM_N]; casadi_real ddqd[ARM_N]; casadi_real dddqd[ARM_N]; }} arm_ref;
typedef struct {{
{fields}
}} rled_mailbox_t;
int main(void) {{
{prints}
  printf("sizeof %zu\\n", sizeof(rled_mailbox_t));
  return 0;
}}
"""


def test_the_header_template_takes_its_struct_body_from_the_layout():
    template = (TEMPLATE_DIR / "target_entry.h.in").read_text()
    assert "@MAILBOX_FIELDS@" in template and "rled_mailbox_t" in template
    body = MAILBOX.c_fields()
    assert [line.split()[1].split("[")[0].rstrip(";") for line in body.splitlines()] == [f.name for f in MAILBOX.fields]


@pytest.mark.parametrize("real, size", [("float", 4), ("double", 8)])
@pytest.mark.parametrize("n", [1, 2, 7])
def test_the_compiler_lays_the_struct_out_at_the_layouts_offsets(tmp_path, real, size, n):
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no host C compiler")
    fields = fill_placeholders(MAILBOX.c_fields(), {"PREFIX": "arm", "UPREFIX": "ARM"}, "the mailbox layout")
    prints = "\n".join(f'  printf("{f.name} %zu\\n", offsetof(rled_mailbox_t, {f.name}));' for f in MAILBOX.fields)
    source = tmp_path / "mailbox.c"
    source.write_text(PROGRAM.format(real=real, n=n, fields=fields, prints=prints))
    exe = tmp_path / "mailbox"
    subprocess.run([cc, "-std=c99", "-Wall", "-Werror", str(source), "-o", str(exe)], check=True)
    out = dict(line.split() for line in subprocess.run([str(exe)], capture_output=True, text=True).stdout.splitlines())
    assert {k: int(v) for k, v in out.items() if k != "sizeof"} == MAILBOX.offsets(n, size)
    assert int(out["sizeof"]) == MAILBOX.size(n, size)


def test_the_layout_refuses_what_c_would_not_lay_out_as_described():
    from rled.codegen.mcu.mailbox import MailboxField, MailboxLayout

    with pytest.raises(ValueError, match="distinct names"):
        MailboxLayout((MailboxField("u", "casadi_real", 1, "a"), MailboxField("u", "casadi_real", 1, "b")))
    with pytest.raises(ValueError, match="int fields are scalars"):
        MailboxField("rc", "int", 1, "return codes")
    with pytest.raises(ValueError, match="a scalar must be casadi_real or int"):
        MailboxField("meas", "@PREFIX@_meas", 0, "q, dq, I")
    with pytest.raises(ValueError, match="4 .float. or 8 .double."):
        MAILBOX.offsets(2, 2)
    with pytest.raises(KeyError, match="no field 'x'"):
        MAILBOX.field("x")
