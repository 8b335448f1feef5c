"""A bf16 run on a CPU without bf16 arithmetic says, once, that fp32 is the faster choice there: emulated bf16
is several times slower (docs/precision.md). Whether the CPU has it is read from /proc/cpuinfo's flags."""

from __future__ import annotations

import dataclasses

import rsd.training.trainer as trainer
from rsd import train
from tests._tiny_train import tiny_config

NOTE = "this CPU has no bf16 arithmetic"


def test_native_bf16_is_read_from_the_cpu_flags(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f avx512_bf16\n")
    assert trainer.native_cpu_bf16(str(info)) is True
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 amx_tile amx_bf16\n")
    assert trainer.native_cpu_bf16(str(info)) is True
    info.write_text("processor\t: 0\nflags\t\t: fpu sse2 avx2 avx512f\n")
    assert trainer.native_cpu_bf16(str(info)) is False
    info.write_text("processor\t: 0\n")
    assert trainer.native_cpu_bf16(str(info)) is None
    assert trainer.native_cpu_bf16(str(tmp_path / "absent")) is None


def test_a_bf16_run_notes_emulated_bf16_and_an_fp32_run_does_not(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(trainer, "native_cpu_bf16", lambda: False)
    train(tiny_config(tmp_path / "bf16", "metra", epochs=1, precision="bf16"))
    assert capsys.readouterr().out.count(NOTE) == 1
    train(tiny_config(tmp_path / "fp32", "metra", epochs=1))
    assert NOTE not in capsys.readouterr().out
    monkeypatch.setattr(trainer, "native_cpu_bf16", lambda: True)
    train(dataclasses.replace(tiny_config(tmp_path / "native", "metra", epochs=1), precision="bf16"))
    assert NOTE not in capsys.readouterr().out
