"""numba's nopython pipeline with ``noalias`` on every array argument, for the compiled batch loops that
LLVM should vectorise (ehers_vehicle.kernels, ehers_suspension.kernels)."""
from __future__ import annotations

from numba.core.compiler import CompilerBase, DefaultPassBuilder


class NoAliasCompiler(CompilerBase):
    """numba's nopython pipeline with ``noalias`` on every array argument (what numba's parfors give their
    gufuncs): for a loop that writes only to arrays that no other argument reaches, so LLVM needs no
    run-time overlap checks between them (without it: "too many memory checks", no vector code). A function
    compiled with it must never be given two overlapping arrays."""

    def define_pipelines(self):
        self.state.flags.noalias = True
        return [DefaultPassBuilder.define_nopython_pipeline(self.state)]
