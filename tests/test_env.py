"""Smoke tests of the FEniCSx environment (run them through docker/run).

Each test checks one thing the project relies on: dolfinx 0.9, PETSc's LU
through MUMPS on one and on two MPI ranks, gmsh meshing into dolfinx,
pyvista rendering off-screen, and an optimised BLAS. The tests marked
``mpi`` are also run by ``mpirun -n 2 python3 -m pytest -m mpi tests``;
they hold on any number of ranks. Imports of dolfinx and friends sit inside
the tests so that the host's plain venv can collect (and deselect) this file,
while inside the environment a missing package is an error, not a skip.

Run as a script, ``python3 tests/test_env.py cantilever`` prints the
solution norm of a small elasticity problem (see
``test_mumps_solution_same_on_one_and_two_ranks``).
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.dolfinx

MUMPS = {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"}


def _elastic_forms(V, body_force):
    """Linear elasticity bilinear and linear forms (E = 1, nu = 0.3)."""
    import ufl

    E, nu = 1.0, 0.3
    mu = E / (2 * (1 + nu))
    lmbda = E * nu / ((1 + nu) * (1 - 2 * nu))

    def eps(w):
        return ufl.sym(ufl.grad(w))

    def sigma(w):
        return 2 * mu * eps(w) + lmbda * ufl.tr(eps(w)) * ufl.Identity(len(w))

    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    return ufl.inner(sigma(u), eps(v)) * ufl.dx, ufl.inner(body_force, v) * ufl.dx


def _l2_norm(expr, msh):
    """Global L2 norm of a UFL expression on ``msh`` (all ranks)."""
    import ufl
    from dolfinx import fem

    local = fem.assemble_scalar(fem.form(ufl.inner(expr, expr) * ufl.dx(domain=msh)))
    return np.sqrt(msh.comm.allreduce(local))


def cantilever_norm():
    """Solve a clamped hexahedral beam under its own weight with MUMPS.

    Returns (ranks, factor solver type, L2 norm of the displacement). The
    discrete problem does not depend on the partition, so the norm agrees
    across rank counts to solver round-off.
    """
    from mpi4py import MPI

    from dolfinx import default_scalar_type, fem, mesh
    from dolfinx.fem.petsc import LinearProblem

    msh = mesh.create_box(
        MPI.COMM_WORLD,
        [np.array([0.0, 0.0, 0.0]), np.array([4.0, 1.0, 1.0])],
        [12, 3, 3],
        mesh.CellType.hexahedron,
    )
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    gravity = fem.Constant(msh, default_scalar_type((0.0, 0.0, -1e-2)))
    a, L = _elastic_forms(V, gravity)
    fdim = msh.topology.dim - 1
    clamped = mesh.locate_entities_boundary(msh, fdim, lambda x: np.isclose(x[0], 0.0))
    bc = fem.dirichletbc(
        np.zeros(3, dtype=default_scalar_type), fem.locate_dofs_topological(V, fdim, clamped), V
    )
    problem = LinearProblem(a, L, bcs=[bc], petsc_options=MUMPS)
    uh = problem.solve()
    if problem.solver.getConvergedReason() <= 0:
        raise RuntimeError(f"KSP failed: reason {problem.solver.getConvergedReason()}")
    solver_type = problem.solver.getPC().getFactorSolverType()
    return msh.comm.size, solver_type, _l2_norm(uh, msh)


def _mpirun_env():
    """The environment for a child mpirun, without this process's MPI state.

    Once mpi4py is initialised (a singleton here), Open MPI/PMIx put the
    process's own job identity into os.environ (OMPI_COMM_WORLD_*, PMIX_*);
    a child mpirun that inherited it would try to join that job. Keep only
    the settings: OMPI_MCA_*, OMPI_ALLOW_*, PRTE_MCA_* and PMIX_MCA_*.
    """
    keep = ("OMPI_MCA_", "OMPI_ALLOW_", "PRTE_MCA_", "PMIX_MCA_")
    return {
        k: v
        for k, v in os.environ.items()
        if not k.startswith(("OMPI_", "PMIX_", "PRTE_")) or k.startswith(keep)
    }


def _run_cantilever(ranks):
    cmd = ["mpirun", "-n", str(ranks), sys.executable, str(Path(__file__).resolve()), "cantilever"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=_mpirun_env())
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}"
    lines = [line.split() for line in proc.stdout.splitlines() if line.startswith("EHD_NORM ")]
    assert len(lines) == 1, f"expected one EHD_NORM line from rank 0:\n{proc.stdout}"
    _, size, solver, norm = lines[0]
    return int(size), solver, float(norm)


def test_dolfinx_is_0_9():
    import dolfinx

    assert dolfinx.__version__.startswith("0.9."), dolfinx.__version__


def test_mumps_solution_same_on_one_and_two_ranks():
    """One and two ranks give the same MUMPS solution norm (1e-10 relative).

    Design: the test starts ``mpirun -n 1`` and ``mpirun -n 2`` of this file
    as a script and compares the printed norms. Comparing in-process would
    need a stored reference norm, which ties the test to mesh and solver
    details and says nothing about partition independence; spawning both
    runs compares like with like, and the two-rank run really distributes
    the matrix over two MUMPS processes. It is not marked ``mpi``: under
    mpirun it would start mpirun inside an MPI job.
    """
    from mpi4py import MPI

    if MPI.COMM_WORLD.size > 1:
        pytest.skip("starts mpirun itself, so not inside an MPI job of several ranks")
    size1, solver1, norm1 = _run_cantilever(1)
    size2, solver2, norm2 = _run_cantilever(2)
    assert (size1, size2) == (1, 2)
    assert solver1 == solver2 == "mumps"
    assert norm1 > 0
    assert abs(norm2 - norm1) <= 1e-10 * norm1, (norm1, norm2)


@pytest.mark.mpi
def test_mumps_reproduces_linear_displacement_exactly():
    """Patch test: a linear displacement field (constant stress, no body
    force) imposed on the whole boundary is reproduced by Q1 elements to
    round-off, on any number of ranks."""
    from mpi4py import MPI

    import ufl
    from dolfinx import default_scalar_type, fem, mesh
    from dolfinx.fem.petsc import LinearProblem

    msh = mesh.create_box(
        MPI.COMM_WORLD,
        [np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])],
        [4, 4, 4],
        mesh.CellType.hexahedron,
    )
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    G = np.array([[1e-3, 2e-3, 0.0], [0.0, -5e-4, 1e-3], [3e-4, 0.0, 2e-3]])

    def exact(x):
        return G @ x

    u_bc = fem.Function(V)
    u_bc.interpolate(exact)
    fdim = msh.topology.dim - 1
    boundary = mesh.locate_entities_boundary(msh, fdim, lambda x: np.full(x.shape[1], True))
    bc = fem.dirichletbc(u_bc, fem.locate_dofs_topological(V, fdim, boundary))
    zero = fem.Constant(msh, default_scalar_type((0.0, 0.0, 0.0)))
    a, L = _elastic_forms(V, zero)
    uh = LinearProblem(a, L, bcs=[bc], petsc_options=MUMPS).solve()

    x = ufl.SpatialCoordinate(msh)
    u_exact = ufl.as_vector([sum(G[i, j] * x[j] for j in range(3)) for i in range(3)])
    error = _l2_norm(uh - u_exact, msh)
    assert error <= 1e-10 * _l2_norm(u_exact, msh), error


@pytest.mark.mpi
def test_gmsh_box_becomes_dolfinx_mesh_of_right_volume():
    from mpi4py import MPI

    import gmsh
    import ufl
    from dolfinx import fem
    from dolfinx.io import gmshio

    comm = MPI.COMM_WORLD
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        if comm.rank == 0:
            box = gmsh.model.occ.addBox(0.0, 0.0, 0.0, 1.0, 2.0, 3.0)
            gmsh.model.occ.synchronize()
            gmsh.model.addPhysicalGroup(3, [box], tag=7)
            gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
            gmsh.model.mesh.generate(3)
        msh, cell_tags, _ = gmshio.model_to_mesh(gmsh.model, comm, 0, gdim=3)
    finally:
        gmsh.finalize()

    volume = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=msh))))
    assert volume == pytest.approx(6.0, rel=1e-12)
    n_cells = comm.allreduce(msh.topology.index_map(3).size_local)
    assert n_cells > 100
    assert set(comm.allreduce(list(np.unique(cell_tags.values)))) == {7}


def test_pyvista_renders_png_off_screen(tmp_path):
    from mpi4py import MPI

    import matplotlib.image
    import pyvista
    from dolfinx import mesh, plot

    msh = mesh.create_unit_cube(MPI.COMM_SELF, 4, 4, 4)
    grid = pyvista.UnstructuredGrid(*plot.vtk_mesh(msh))
    grid.point_data["z"] = grid.points[:, 2]
    png = tmp_path / "cube.png"
    plotter = pyvista.Plotter(off_screen=True, window_size=(320, 240))
    try:
        plotter.add_mesh(grid, scalars="z", show_edges=True)
        plotter.screenshot(str(png))
    finally:
        plotter.close()

    assert png.is_file()
    assert png.stat().st_size > 2000
    image = matplotlib.image.imread(png)
    assert image.shape[:2] == (240, 320)
    colours = np.unique(image.reshape(-1, image.shape[-1]), axis=0)
    assert len(colours) > 20, "the rendered image is (nearly) uniform"


def _mapped_libraries():
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "/" in line.split()[-1]}
    return {p for p in paths if os.path.basename(p).startswith(("libblas", "liblapack", "libopenblas"))}


def test_blas_and_lapack_are_openblas():
    """numpy, scipy and PETSc load BLAS/LAPACK through Debian's alternatives;
    every such library mapped into this process must be OpenBLAS (the
    reference BLAS made MUMPS 10x slower)."""
    import numpy
    import scipy.linalg
    from petsc4py import PETSc  # noqa: F401  (loads PETSc's BLAS/LAPACK)

    a = numpy.random.default_rng(0).random((64, 64))
    scipy.linalg.lu_factor(a @ a.T)
    libraries = _mapped_libraries()
    assert any(os.path.basename(p).startswith("libblas") for p in libraries), libraries
    assert any(os.path.basename(p).startswith("liblapack") for p in libraries), libraries
    not_openblas = {p for p in libraries if "openblas" not in os.path.realpath(p)}
    assert not not_openblas, f"not OpenBLAS: {not_openblas}"


if __name__ == "__main__":
    if sys.argv[1:] != ["cantilever"]:
        sys.exit(f"usage: {sys.argv[0]} cantilever")
    size, solver, norm = cantilever_norm()
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        print(f"EHD_NORM {size} {solver} {norm:.17e}", flush=True)
