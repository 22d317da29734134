"""Apply the Auto-Robotist "fast-static" simulator patch to an extracted evogym 2.0.0 sdist.

Usage: python apply.py SRC_DIR [--stock-so PATH]      (or: python apply.py --print-id)

* Checks the sha256 of every upstream file it edits and fails loudly (exit 1) when the source is
  not the evogym 2.0.0 it was written for.
* Adds ``FastStatic.cpp`` (the fast substep, see its header comment) and ``FastStaticId.h`` (the
  ids) to ``evogym/simulator/SimulatorCPP``; hooks the substep into ``Environment::step``
  (falling back to the stock code when the world's layout is not one it handles); exposes the
  simulator build id as ``evogym.simulator_cpp.AUTOROBOTIST_SIMULATOR_BUILD``.
* Adds ``FusedStep.cpp`` (a task env's step in one call, no physics: see its header comment),
  compiled with ``-ffp-contract=off``, as ``evogym.simulator_cpp.FusedStepper``.
* Adds ``Normalize.cpp`` (the PPO loop's observation and reward normalisation, no physics: see its
  header comment), compiled the same way, as ``evogym.simulator_cpp.ObsNormalizer`` and
  ``reward_normalize``.
* Two ids, both derived from the sources: the *physics id* (``simulator_build()``,
  ``fast-static-<sha256 prefix of physics_digest()>``, exposed as ``AUTOROBOTIST_SIMULATOR_BUILD``)
  covers what can change a trajectory (``FastStatic.cpp`` and the hooks this script puts into
  EvoGym), and is in every cached evaluation's key; the *helpers id* (``helpers_build()``,
  ``helpers-<sha256 prefix>``, ``AUTOROBOTIST_HELPERS_ID``) covers the code that runs no physics
  (``FusedStep.cpp``, ``Normalize.cpp``, and this script's glue).  The *patch id*
  (``patch_id()``, ``<physics id>+<helpers id>``, ``AUTOROBOTIST_PATCH_ID``) names the wheel: setup
  rebuilds when either part changes, while cached fitnesses stay valid across a helpers change.
* Makes ``evogym/__init__.py`` honour ``AUTOROBOTIST_SIMULATOR=stock`` by loading the unpatched
  extension shipped next to it (``evogym/stock_simulator/``, copied from ``--stock-so``).
* Idempotent: a marker file records the applied build id; applying the same patch again changes
  nothing, a different one is refused (extract a fresh source tree instead).

Prints the patch id on stdout.
"""

from __future__ import annotations

import argparse
import hashlib
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SIM = "evogym/simulator/SimulatorCPP"
MARKER = ".autorobotist-simulator-patch"

UPSTREAM_SHA256 = {
    f"{SIM}/PhysicsEngine.h": "911227b61f85fec32e803d92fb97f782caae60b10e5e9f45275c66531d43afb6",
    f"{SIM}/Environment.cpp": "85f67d552d8523b1797fafd534ba794e5c27baa3e8b67087759c99876ba00cce",
    f"{SIM}/PythonBindings.cpp": "e195e9814be45d4518a0d4c06882e84e7307f4330392aa740c62915ed988622e",
    f"{SIM}/CMakeLists.txt": "16aaddec6735309f47169bb083697e379ef032f9ebb033745dfe4b957e25211a",
    "evogym/__init__.py": "0e4b952fe5ba03230669c614ac5c9770134a47ba2f4b855747bd0a1e121e33ab",
}

HEADER_MEMBERS = """
	// ---- Auto-Robotist fast-static patch (FastStatic.cpp) ----
	long fs_layout_points = -1, fs_layout_edges = -1, fs_layout_objects = -1, fs_layout_edge_vec = -1;
	bool fs_enabled = false;
	bool fs_static_negative_zero = false;
	vector<char> fs_class, fs_object_static, fs_object_rigid;
	vector<vector<char>> fs_boxel_static;
	vector<int> fs_compact_of_point, fs_points, fs_g_points, fs_g2_points;
	vector<int> fs_active12, fs_active34, fs_fixed_compact;
	vector<int> fs_edges12, fs_ca12, fs_cb12, fs_sel34;
	vector<double> fs_mass_x, fs_mass_y, fs_mass_g, fs_spring_const, fs_length_eq, fs_g_cache;
	vector<double> fs_state[4], fs_stage[4], fs_k[4][4];
	vector<double> fs_fx, fs_fy, fs_qx, fs_qy;
	vector<int> fs_dirty_points, fs_dirty_edges, fs_static_flag_points, fs_static_flag_edges;
	struct FsNode { double x0, y0, x1, y1, area; int a, b, boxel; char leaf, g; };  // a tree node, compact
	struct FsLeaf { int pts[4]; int corner[4]; int grid; };  // a voxel as the narrow phase reads it
	vector<vector<FsLeaf>> fs_leaves;  // per object, per voxel
	bool fs_static_surface_set = false;  // static objects' surface flags set (once per layout)
	vector<vector<FsNode>> fs_nodes;  // per object: its tree, boxes as of this substep's refit
	vector<vector<unsigned long long>> fs_pair_bits;  // per object: self-pair leaf pairs with no point inside
	vector<pair<int, size_t>> fs_pair_set;  // the bits set this substep (object, pair)
	vector<int> fs_pair_leaves;
	bool fs_hit = false;
	vector<int> fs_self_count;  // per object: non-adjacent leaf pairs of its self-pair this substep
	bool fs_self_valid = false;  // fs_self_count is this substep's (the fast substep ran)

	bool fs_layout_current() const;
	void fs_build_layout();
	void fs_refresh_static();
	void fs_resolve_collisions();
	void fs_copy_boxes(int o);
	struct FsPairWalk {  // one object pair's traversal: what every visit of a node pair reads
		const FsNode* A; const FsNode* B; const FsLeaf* LA; const FsLeaf* LB; SimObject* object_a; SimObject* object_b;
		unsigned long long* bits; int ia, L; bool only_static, same, count_self;
	};
	void fs_resolve_object_collisions(int ia, int ib, bool only_static);
	void fs_walk(const FsPairWalk& w, int an, int bn);
	void fs_resolve_boxel_collisions(Boxel* main, Boxel* ref, const FsLeaf& lm, const FsLeaf& lr);
	void fs_resolve_point_boxel_collisions(int p_index, Boxel* main, Boxel* ref);
	void fs_update_actuators();
	void fs_forces(vector<double>* s, vector<double>* k, const vector<int>& active, const vector<int>* sel, double dt);
	void fs_step_rk4(double dt);
	void fs_resolve_edge_constraints();

	// one physics substep, bit-identical to stock; false: layout not handled, run the stock substep
	bool fs_substep(double dt);
	// is_any_robot_self_colliding() of this substep, from the counts its collision pass took
	bool fs_robot_self_colliding();
	void fs_invalidate();
	void fp_floor(double dt), fp_floor_once(double dt);  // the profiling build's floor replay (-DFS_PROFILE)
"""

STOCK_STEP = """	physics_handler.resolve_collisions();
	physics_handler.update_actuators();
	// print_poses();
	physics_handler.step_rk4(0.0001);
	// print_poses();
	
	//physics_handler.step_rk4(0.00000005);
	//physics_handler.step_rk4(0.00001);
	physics_handler.resolve_edge_constraints();
	physics_handler.update_true_vel(0.0001);
"""

PATCHED_STEP = """	if (!physics_handler.fs_substep(0.0001)) {  // Auto-Robotist fast-static patch
	physics_handler.resolve_collisions();
	physics_handler.update_actuators();
	physics_handler.step_rk4(0.0001);
	physics_handler.resolve_edge_constraints();
	physics_handler.update_true_vel(0.0001);
	}
"""

INIT_PY = '''import os as _os

_choice = _os.environ.get("AUTOROBOTIST_SIMULATOR", "patched").strip().lower() or "patched"
if _choice not in ("patched", "stock"):
    raise ImportError(
        f"AUTOROBOTIST_SIMULATOR must be 'patched' or 'stock', got {_os.environ['AUTOROBOTIST_SIMULATOR']!r}"
    )
if _choice == "stock":  # the unpatched extension, built from the same sdist (Auto-Robotist)
    import glob as _glob
    import importlib.machinery as _machinery
    import importlib.util as _util
    import sys as _sys

    _found = sorted(_glob.glob(_os.path.join(_os.path.dirname(__file__), "stock_simulator", "simulator_cpp*.so")))
    if not _found:
        raise ImportError("AUTOROBOTIST_SIMULATOR=stock but this evogym has no stock_simulator/ build")
    _loader = _machinery.ExtensionFileLoader("evogym.simulator_cpp", _found[0])
    _spec = _util.spec_from_file_location("evogym.simulator_cpp", _found[0], loader=_loader)
    _module = _util.module_from_spec(_spec)
    _sys.modules["evogym.simulator_cpp"] = _module
    _spec.loader.exec_module(_module)

'''


SELF_CHECK_OLD = "\treturn physics_handler.is_any_robot_self_colliding();\n"
SELF_CHECK_NEW = "\treturn physics_handler.fs_robot_self_colliding();  // Auto-Robotist fast-static patch\n"

INVALIDATE_OLD = "\tpoints_pos_last = points_pos;\n\tpoints_vel_true = points_vel;\n"
INVALIDATE_NEW = INVALIDATE_OLD + "\tphysics_handler.fs_invalidate();\n"

FUSED_CMAKE = """
# Auto-Robotist fused step: every product and sum a separate IEEE operation, as numpy computes them
if(NOT MSVC)
    set_source_files_properties(${SOURCE_DIR}/FusedStep.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
    set_source_files_properties(${SOURCE_DIR}/Normalize.cpp PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
endif()
"""


PHYSICS_SOURCES = ("FastStatic.cpp",)
"""The files of this directory that run physics (with the hooks below, ``physics_digest()``)."""

HELPER_SOURCES = ("apply.py", "FusedStep.cpp", "Normalize.cpp")
"""The files that run no physics: the fused env step's observation and reward assembly, the PPO
loop's normaliser kernels, and this script (its physics hooks are in ``physics_digest()`` too)."""


def physics_digest() -> str:
    """sha256 of everything this patch changes in the physics: the substep and its hooks."""
    h = hashlib.sha256()
    for name in PHYSICS_SOURCES:
        h.update((HERE / name).read_bytes())
    for text in (HEADER_MEMBERS, STOCK_STEP, PATCHED_STEP, INVALIDATE_OLD, INVALIDATE_NEW, SELF_CHECK_OLD,
                 SELF_CHECK_NEW):
        h.update(b"\0" + text.encode())
    return h.hexdigest()


def simulator_build() -> str:
    """The physics id, ``fast-static-<first 12 hex digits of physics_digest()>``: recorded with every
    evaluation and part of every cache key, so it changes exactly when the physics sources do."""
    return "fast-static-" + physics_digest()[:12]


def helpers_build() -> str:
    """The helpers id, ``helpers-<first 12 hex digits of the sha256 of HELPER_SOURCES>``: recorded
    with every evaluation, never in a cache key (no helper moves a point)."""
    h = hashlib.sha256()
    for name in HELPER_SOURCES:
        h.update(name.encode() + b"\0" + (HERE / name).read_bytes())
    return "helpers-" + h.hexdigest()[:12]


def patch_id() -> str:
    """``<physics id>+<helpers id>``: the wheel's id (setup caches and reinstalls by it)."""
    return simulator_build() + "+" + helpers_build()


def fail(msg: str) -> None:
    print(f"[evogym-patch] ERROR: {msg}", file=sys.stderr)
    sys.exit(1)


def replace_once(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    if text.count(old) != 1:
        fail(f"{path}: expected exactly one occurrence of {old[:60]!r}; upstream source differs")
    path.write_text(text.replace(old, new))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path, nargs="?", help="extracted evogym-2.0.0 sdist")
    ap.add_argument("--stock-so", type=Path, help="stock simulator_cpp*.so to ship as evogym/stock_simulator/")
    ap.add_argument("--print-id", action="store_true", help="print the patch id and exit")
    ap.add_argument("--print-physics-digest", action="store_true", help="print physics_digest() and exit")
    args = ap.parse_args()
    if args.print_physics_digest:
        print(physics_digest())
        return
    pid = patch_id()
    if args.print_id:
        print(pid)
        return
    if args.src is None:
        ap.error("SRC_DIR is required")
    src: Path = args.src
    marker = src / MARKER
    if marker.exists():
        old = marker.read_text().strip()
        if old != pid:
            fail(f"{src} already carries simulator patch {old}, not {pid}: extract a fresh sdist")
        print(pid)
        return
    for rel, digest in UPSTREAM_SHA256.items():
        f = src / rel
        if not f.is_file():
            fail(f"{f} is missing: not an evogym 2.0.0 sdist")
        got = hashlib.sha256(f.read_bytes()).hexdigest()
        if got != digest:
            fail(f"{f} has sha256 {got}, expected {digest} (evogym 2.0.0): refusing to patch")

    sim = src / SIM
    replace_once(sim / "PhysicsEngine.h", "\tvoid update_actuators();\n};",
                 "\tvoid update_actuators();\n" + HEADER_MEMBERS + "};")
    replace_once(sim / "Environment.cpp", STOCK_STEP, PATCHED_STEP)
    replace_once(sim / "Environment.cpp", INVALIDATE_OLD, INVALIDATE_NEW)
    replace_once(sim / "Environment.cpp", SELF_CHECK_OLD, SELF_CHECK_NEW)
    replace_once(
        sim / "PythonBindings.cpp",
        '\tm.doc() = "A module for Robot API in c++";',
        '\tm.doc() = "A module for Robot API in c++";'
        '\n\tm.attr("AUTOROBOTIST_SIMULATOR_BUILD") = AUTOROBOTIST_SIMULATOR_BUILD;'
        '\n\tm.attr("AUTOROBOTIST_PATCH_ID") = AUTOROBOTIST_PATCH_ID;'
        '\n\tm.attr("AUTOROBOTIST_HELPERS_ID") = AUTOROBOTIST_HELPERS_ID;'
        '\n\tautorobotist_bind_fused_step(m);\n\tautorobotist_bind_normalize(m);',
    )
    replace_once(sim / "PythonBindings.cpp", '#include "Camera.h"\n',
                 '#include "Camera.h"\n#include "FastStaticId.h"\n')
    replace_once(
        sim / "PythonBindings.cpp",
        "namespace py = pybind11;\n",
        "namespace py = pybind11;\n\nvoid autorobotist_bind_fused_step(py::module_& m);  // FusedStep.cpp\n"
        "void autorobotist_bind_normalize(py::module_& m);  // Normalize.cpp\n",
    )
    cmake = sim / "CMakeLists.txt"
    cmake.write_text(cmake.read_text() + FUSED_CMAKE)
    shutil.copyfile(HERE / "FastStatic.cpp", sim / "FastStatic.cpp")
    shutil.copyfile(HERE / "FusedStep.cpp", sim / "FusedStep.cpp")
    shutil.copyfile(HERE / "Normalize.cpp", sim / "Normalize.cpp")
    (sim / "FastStaticId.h").write_text(
        f'#pragma once\n#define AUTOROBOTIST_SIMULATOR_BUILD "{simulator_build()}"\n'
        f'#define AUTOROBOTIST_PATCH_ID "{pid}"\n'
        f'#define AUTOROBOTIST_HELPERS_ID "{helpers_build()}"\n'
    )

    init = src / "evogym/__init__.py"
    init.write_text(INIT_PY + init.read_text())
    if args.stock_so is not None:
        if not args.stock_so.is_file():
            fail(f"stock extension {args.stock_so} not found")
        dest = src / "evogym/stock_simulator"
        dest.mkdir(exist_ok=True)
        shutil.copyfile(args.stock_so, dest / args.stock_so.name)
        replace_once(
            src / "pyproject.toml",
            '"evogym.envs" = ["sim_files/*.json"]',
            '"evogym.envs" = ["sim_files/*.json"]\nevogym = ["stock_simulator/*.so"]',
        )
    marker.write_text(pid + "\n")
    print(pid)


if __name__ == "__main__":
    main()
