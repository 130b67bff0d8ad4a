"""Compile CT's kernels ahead of time: ``python scripts/build_kernels.py [OUT_DIR]``.

Builds ``tracker/ct_kernels.py``'s functions with numba's ``pycc`` (its signatures,
``ct_kernels.SIGNATURES``, for this machine's CPU) into the extension module
``_ct_aot_<digest>`` in OUT_DIR (default: the ``tracker`` package folder), named by the digest of
that file, so ``tracker.ct`` loads it only while the file is unchanged and otherwise JIT-compiles the
same functions. ``scripts/setup.sh`` runs it; without a C compiler it fails and ctrack keeps the JIT.
Older modules of other digests in OUT_DIR are removed.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def build(out_dir: Path) -> Path:
    """Compile the kernels into ``out_dir``; returns the module file."""
    from numba.core.errors import NumbaPendingDeprecationWarning

    warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)  # pycc's notice; it still works in 0.6x
    from numba.pycc import CC

    from tracker import ct_kernels
    from tracker.ct import _kernel_digest

    name = f"_ct_aot_{_kernel_digest()}"
    cc = CC(name)
    cc.output_dir = str(out_dir)
    cc.target_cpu = "host"  # as the JIT compiles: this machine's vector units
    cc.verbose = False
    for fn_name, signature in ct_kernels.SIGNATURES.items():
        cc.export(fn_name, signature)(getattr(ct_kernels, fn_name))
    out_dir.mkdir(parents=True, exist_ok=True)
    cc.compile()
    built = [p for p in out_dir.glob(f"{name}.*") if p.suffix in (".so", ".pyd")]
    if not built:
        raise RuntimeError(f"pycc wrote no {name} module into {out_dir}")
    for old in out_dir.glob("_ct_aot_*"):
        if not old.name.startswith(name + "."):
            old.unlink()
    return built[0]


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "tracker"
    try:
        path = build(out)
    except Exception as err:  # a missing compiler, a read-only tree: ctrack still runs, on the JIT
        print(f"build_kernels: not built ({type(err).__name__}: {err}); tracker.ct JIT-compiles its kernels",
              file=sys.stderr)
        return 1
    print(f"build_kernels: {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
