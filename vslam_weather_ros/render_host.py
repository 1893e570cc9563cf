"""Which machine rendered a sequence: the GL renderer and the CPU under it.

The same id and seed give bit-identical frames on one machine (the tests check it), yet the
same sequence rendered on two boots of our VM differed: the baseline VO of terrain_snow moved
from 5.38 to 5.69 m between 2026-12-20 and 2026-12-21 with the same code and weather digests,
while 30 frames rendered twice within one boot were byte-identical.  llvmpipe compiles its
shaders for the CPU it finds (the renderer string names its vector width: ``llvmpipe (LLVM
15.0.6, 256 bits)``), and a VM moved to another host may get other instructions (AVX-512).
The width alone is not it: ``LP_NATIVE_VECTOR_WIDTH=128`` renders 5 frames of urban_fog_50
(320x240) byte-identical to 256 here; OpenCV, under the VO and ORB-SLAM3, also picks its SIMD
code per CPU.  Each sequence records where it was rendered (``sequence.yaml``
``software.render_host``), so the next difference can be traced to a host instead of guessed.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
import functools
import hashlib
from pathlib import Path
from typing import Any, Mapping

#: CPU features that change what code LLVM may emit for llvmpipe (and so its rounding).
SIMD_FLAGS = ('sse4_1', 'sse4_2', 'avx', 'avx2', 'fma', 'f16c', 'avx512f', 'avx512bw',
              'avx512vl', 'avx512dq')


@dataclass(frozen=True)
class RenderHost:
    """What decides a render beyond our code: the GL implementation and the CPU.

    Attributes:
        gl_renderer: ``GL_RENDERER`` (llvmpipe names its LLVM and vector width).
        gl_version: ``GL_VERSION`` (names the Mesa release).
        cpu_model: ``model name`` of ``/proc/cpuinfo`` (a VM may show a generic one).
        cpu_simd: the :data:`SIMD_FLAGS` the CPU has, in that order.
        cpu_flags: 12 hex digits over every CPU flag (sorted): any other difference.
    """

    gl_renderer: str = ''
    gl_version: str = ''
    cpu_model: str = ''
    cpu_simd: str = ''
    cpu_flags: str = ''

    def as_dict(self) -> dict[str, str]:
        return asdict(self)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> RenderHost:
        return cls(**{k: str(data[k]) for k in cls.__dataclass_fields__ if k in data})

    def differences(self, other: RenderHost) -> list[str]:
        """``name: ours vs theirs`` for each recorded field that differs (unknown ones skip)."""
        mine, theirs = self.as_dict(), other.as_dict()
        return [f'{k}: {mine[k]} vs {theirs[k]}' for k in mine
                if mine[k] and theirs[k] and mine[k] != theirs[k]]


def cpu_facts(cpuinfo: Path = Path('/proc/cpuinfo')) -> tuple[str, str, str]:
    """(model, SIMD flags present, digest of all flags); empty strings where unreadable."""
    try:
        lines = cpuinfo.read_text(errors='replace').splitlines()
    except OSError:
        return '', '', ''
    fields: dict[str, str] = {}
    for line in lines:  # the first processor's block is enough: a VM's vCPUs are alike
        key, _, value = line.partition(':')
        fields.setdefault(key.strip(), value.strip())
    flags = set(fields.get('flags', '').split())
    simd = ' '.join(f for f in SIMD_FLAGS if f in flags)
    digest = hashlib.sha256(' '.join(sorted(flags)).encode()).hexdigest()[:12] if flags else ''
    return fields.get('model name', ''), simd, digest


def _gl_strings() -> tuple[str, str]:
    """GL_RENDERER and GL_VERSION of a throwaway 1x1 MuJoCo context (MUJOCO_GL's backend)."""
    import mujoco
    from OpenGL import GL

    context = mujoco.GLContext(1, 1)
    try:
        context.make_current()
        return (GL.glGetString(GL.GL_RENDERER).decode(errors='replace'),
                GL.glGetString(GL.GL_VERSION).decode(errors='replace'))
    finally:
        context.free()


@functools.lru_cache(maxsize=1)
def current_render_host() -> RenderHost:
    """This process's render host; the GL strings say ``unknown (why)`` without GL.

    The context is made current in a thread of its own: a GL context is current per thread,
    so the caller's own rendering context (if any) stays current where it was.
    """
    model, simd, digest = cpu_facts()
    try:
        with ThreadPoolExecutor(max_workers=1) as pool:
            renderer, version = pool.submit(_gl_strings).result(timeout=60)
    except Exception as err:  # noqa: BLE001 - provenance must never stop a generation
        renderer = version = f'unknown ({type(err).__name__}: {err})'[:200]
    return RenderHost(renderer, version, model, simd, digest)
