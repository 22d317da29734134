// Auto-Robotist patch to the EvoGym 2.0.0 simulator ("fast-static"): one physics substep computing
// exactly what PhysicsEngine's stock substep computes for every point that can move, bit for bit,
// while skipping work that cannot influence any moving point.
//
// Points are classified once per world layout:
//   M  moving: not fixed;
//   F  fixed, joined by a spring to an M point (an anchored bridge's anchors);
//   G  fixed, no spring to an M point (the ground, walls, a bridge's platforms).
// Why G can be skipped: springs never leave the object group they were created in, collision
// forces are computed once per substep from committed positions, and the RK4 update of a fixed
// point is masked to zero.  Inside one RK4 substep a fixed point does move through the stages
// (stage 3 and 4 positions depend on its stage 1 and 2 forces), so the forces on F points are
// computed in stages 1 and 2 (they need the committed positions of their G neighbours, "G1") and
// the forces on M points in all four stages; nothing else about a fixed point reaches a moving one.
// The stock code integrates, collides and constrains all of them.
//
// Per substep this code therefore
//   * refits the bounding-volume trees of objects made only of G points only when some G point's
//     position or velocity changed bit-wise (revert, translate_object, the rigid-edge pass);
//   * traverses collisions between object pairs in stock order, skipping pairs of such objects
//     and leaf pairs of two all-G boxels, with allocation-free copies of the stock point/boxel
//     routines (same arithmetic, same order), skipping a leaf paired with itself and the mirrored
//     visit (B, A) of an object's self-pair (A, B) when (A, B) found no point inside;
//   * keeps the visual collision flags as stock leaves them (the flags of skipped pairs depend on
//     G positions only and are recomputed when those change; last substep's flags are cleared by
//     list rather than over the whole world);
//   * runs update_actuators, the four RK4 stages and the soft edge constraints on a compact gather
//     of M, F and G1 points with each spring in its original order, only for the springs that
//     touch the points whose forces a stage needs; the rigid-edge pass is stock's.
//   * counts, while it visits a robot's self-pair, the leaf pairs stock's end-of-substep check
//     (is_any_robot_self_colliding) counts: that check walks the same tree with the same bounding
//     boxes (refitted once, at the start of the substep) by the same recursion, so its leaf pairs are
//     the ones this traversal visits, and its answer is taken from the count instead of a second walk.
//   * walks the object pairs' trees on a compact copy of their nodes (box, area, children; refreshed
//     after each refit), by stock's recursion, so it visits the same node pairs in the same order;
//   * computes the springs' lengths and forces (update_actuators, the RK4 stages, the soft edge
//     constraints) two springs at a time in SSE2 lanes: the same correctly rounded IEEE operations
//     (sqrt, division, products, sums) as the scalar expressions, a branch's 0.0 as a mask's zero bits;
//     the forces are still added to the points one spring after the other, in stock's order.
// Floating-point expressions are written in the same association as stock's Eigen expressions;
// with SSE2 (no FMA, no -ffast-math) packet and scalar arithmetic agree bit for bit, and tanh of a
// double is std::tanh on both paths.  Signed zeros are kept too: stock adds the masked update
// (+0.0) to every fixed point, which turns -0.0 into +0.0; so does this code.
#include "PhysicsEngine.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#if defined(__SSE2__)  // x86-64 always; elsewhere the scalar loops below do every spring
#include <emmintrin.h>
#define FS_SSE2 1
#endif

enum { FS_M = 0, FS_F = 1, FS_G = 2 };

#ifdef FS_PROFILE
// ---------------------------------------------------------------------------------------------
// Profiling build only (compiled with -DFS_PROFILE by bench/bench_sim_floor.py, never shipped):
// per-phase CPU-time timers, counts of the work a substep does, and the "floor": the same
// arithmetic (spring, point, narrow-phase and contact operations, in the same order) replayed on
// flat arrays without the tree recursion, the per-object containers and the bookkeeping.  Every
// 16th substep logs its work for the replay and is not timed; the others are.
#include <time.h>
namespace {
enum { FP_REFIT, FP_WALK, FP_ACT, FP_RK4, FP_CONS, FP_TRUEVEL, FP_SELF, FP_FLOOR_SPRINGS, FP_FLOOR_BROAD,
       FP_FLOOR_NARROW, FP_FLOOR_CONTACTS, FP_FLOOR_REFIT, FP_NT };
enum { FC_SUBSTEPS, FC_TIMED, FC_POINTS, FC_COMPACT, FC_A12, FC_A34, FC_M12, FC_M34, FC_NODE_PAIRS,
       FC_LEAF_PAIRS, FC_BOXEL_TESTS, FC_POINT_TESTS, FC_POINT_HITS, FC_CONTACTS, FC_CANDIDATES,
       FC_GROUND, FC_REFIT_NODES, FC_EDGES, FC_FLOOR_RUNS, FC_NC };
double fp_t[FP_NT];
unsigned long long fp_n[FC_NC];
bool fp_record = false, fp_timed = false;
double fp_last = 0.0;
std::vector<const double*> fp_pairs;  // per visited node pair: the two boxes (x0, y0, x1, y1)
std::vector<int> fp_tests;            // per point-in-boxel test: p, tl, tr, bl, br
std::vector<int> fp_contacts;         // per contact: p, edge a, edge b, candidates, then 2 per candidate
std::vector<int> fp_refit;            // per refitted node: -1, 4 corners (leaf) or -2, child, child, 0, 0
inline double fp_now() {  // this thread's CPU time: a shared machine's waits are not counted
	timespec ts;
	clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
	return ts.tv_sec + 1e-9 * ts.tv_nsec;
}
inline void fp_mark(int phase) {
	if (!fp_timed)
		return;
	double now = fp_now();
	fp_t[phase] += now - fp_last;
	fp_last = now;
}
volatile double fp_sink;
}  // namespace

// t[FP_NT] seconds per phase, n[FC_NC] counts; reset != 0 zeroes them after reading
extern "C" __attribute__((visibility("default"))) int autorobotist_fs_profile(double* t, unsigned long long* n, int reset) {
	if (t) std::memcpy(t, fp_t, sizeof(fp_t));
	if (n) std::memcpy(n, fp_n, sizeof(fp_n));
	if (reset) {
		std::memset(fp_t, 0, sizeof(fp_t));
		std::memset(fp_n, 0, sizeof(fp_n));
	}
	return FP_NT * 1000 + FC_NC;
}
#define FP_MARK(phase) fp_mark(phase)
#define FP_COUNT(c, k) (fp_n[c] += (k))
#else
#define FP_MARK(phase) ((void)0)
#define FP_COUNT(c, k) ((void)0)
#endif

void PhysicsEngine::fs_invalidate() { fs_layout_points = -1; }

bool PhysicsEngine::fs_layout_current() const {
	return fs_layout_points == pos->cols() && fs_layout_edges == a_index->cols() &&
		fs_layout_objects == (long)objects->size() && fs_layout_edge_vec == (long)edges->size();
}

void PhysicsEngine::fs_build_layout() {
	const int N = pos->cols();
	const int E = a_index->cols();
	const int O = objects->size();
	fs_layout_points = N;
	fs_layout_edges = E;
	fs_layout_objects = O;
	fs_layout_edge_vec = edges->size();
	fs_enabled = false;

	if (N == 0 || O == 0 || (long)edges->size() != E || b_index->cols() != E || mass->cols() != N || fixed->cols() != N)
		return;

	// springs must stay inside one read_object_* call's point range [min, max]
	vector<int> range_of_point(N, -1);
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		int lo = obj->min_point_index, hi = obj->max_point_index;
		if (lo < 0 || hi >= N || lo > hi)
			return;
		for (int p = lo; p <= hi; p++) {
			if (range_of_point[p] != -1 && range_of_point[p] != lo)
				return;  // overlapping ranges: not the layout this code was written for
			range_of_point[p] = lo;
		}
	}
	for (int p = 0; p < N; p++) {
		if (range_of_point[p] == -1)
			return;
		if ((*fixed)(0, p) != (*fixed)(1, p))
			return;
	}
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (a < 0 || a >= N || b < 0 || b >= N || range_of_point[a] != range_of_point[b])
			return;
		if (edges->at(e).a_index != a || edges->at(e).b_index != b)
			return;
	}

	// classes M, F, G and the G points next to F (G1)
	fs_class.assign(N, FS_G);
	for (int p = 0; p < N; p++)
		if (!(*fixed)(0, p))
			fs_class[p] = FS_M;
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (fs_class[a] == FS_M && fs_class[b] != FS_M) fs_class[b] = FS_F;
		if (fs_class[b] == FS_M && fs_class[a] != FS_M) fs_class[a] = FS_F;
	}
	vector<char> in_compact(N, 0);
	for (int p = 0; p < N; p++)
		if (fs_class[p] != FS_G)
			in_compact[p] = 1;
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (fs_class[a] == FS_F && fs_class[b] == FS_G) in_compact[b] = 1;
		if (fs_class[b] == FS_F && fs_class[a] == FS_G) in_compact[a] = 1;
	}

	// compact numbering (ascending global index) and per-stage point and spring lists
	fs_compact_of_point.assign(N, -1);
	fs_points.clear();
	fs_g_points.clear();
	fs_g2_points.clear();
	for (int p = 0; p < N; p++) {
		if (fs_class[p] == FS_G) {
			fs_g_points.push_back(p);
			if (!in_compact[p])
				fs_g2_points.push_back(p);
		}
		if (!in_compact[p])
			continue;
		fs_compact_of_point[p] = fs_points.size();
		fs_points.push_back(p);
	}
	const int n = fs_points.size();
	fs_active12.clear();
	fs_active34.clear();
	fs_fixed_compact.clear();
	for (int i = 0; i < n; i++) {
		int c = fs_class[fs_points[i]];
		if (c != FS_G) fs_active12.push_back(i);
		if (c == FS_M) fs_active34.push_back(i);
		if (c != FS_M) fs_fixed_compact.push_back(i);
	}
	fs_edges12.clear();
	fs_ca12.clear();
	fs_cb12.clear();
	fs_sel34.clear();
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (fs_class[a] == FS_G && fs_class[b] == FS_G)
			continue;
		if (fs_class[a] == FS_M || fs_class[b] == FS_M)
			fs_sel34.push_back(fs_edges12.size());
		fs_edges12.push_back(e);
		fs_ca12.push_back(fs_compact_of_point[a]);
		fs_cb12.push_back(fs_compact_of_point[b]);
	}
	const int m = fs_edges12.size();
	fs_mass_x.resize(n);
	fs_mass_y.resize(n);
	fs_mass_g.resize(n);
	for (int i = 0; i < n; i++) {
		int p = fs_points[i];
		fs_mass_x[i] = (*mass)(0, p);
		fs_mass_y[i] = (*mass)(1, p);
		fs_mass_g[i] = (*mass)(0, p);  // gravity uses row 0 of the mass matrix
	}
	fs_spring_const.resize(m);
	fs_length_eq.resize(m);
	for (int j = 0; j < m; j++)
		fs_spring_const[j] = (*spring_const)[fs_edges12[j]];
	for (int k = 0; k < 4; k++) {
		fs_state[k].assign(n, 0.0);  // x, y, vx, vy at the start of the substep
		fs_stage[k].assign(n, 0.0);
		for (int s = 0; s < 4; s++)
			fs_k[s][k].assign(n, 0.0);
	}
	fs_fx.assign(n, 0.0);
	fs_fy.assign(n, 0.0);
	fs_qx.assign(m, 0.0);
	fs_qy.assign(m, 0.0);

	// boxels made of G points only; objects made of such boxels only ("static objects")
	fs_object_static.assign(O, 0);
	fs_object_rigid.assign(O, 0);
	fs_boxel_static.assign(O, vector<char>());
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		bool all = true;
		fs_boxel_static[o].assign(obj->boxels.size(), 0);
		for (int j = 0; j < (int)obj->boxels.size(); j++) {
			Boxel& bx = obj->boxels[j];
			bool g = fs_class[bx.point_top_left_index] == FS_G && fs_class[bx.point_top_right_index] == FS_G &&
				fs_class[bx.point_bot_left_index] == FS_G && fs_class[bx.point_bot_right_index] == FS_G;
			fs_boxel_static[o][j] = g ? 1 : 0;
			all = all && g;
			if (bx.cell_type == CELL_RIGID)
				fs_object_rigid[o] = 1;
		}
		fs_object_static[o] = (all && !obj->is_robot) ? 1 : 0;
	}
	// per voxel, what the narrow phase reads of it: its points as ints (Boxel::points holds them as
	// floats, exact: every index is below 2^24, checked) in Boxel::points' order, its corners, its cell
	fs_leaves.assign(O, vector<FsLeaf>());
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		fs_leaves[o].resize(obj->boxels.size());
		for (int j = 0; j < (int)obj->boxels.size(); j++) {
			const Boxel& bx = obj->boxels[j];
			FsLeaf& lf = fs_leaves[o][j];
			for (int k = 0; k < 4; k++) {
				const float f = bx.points[k];
				if (!(f >= 0.0f && f < 16777216.0f) || (float)(int)f != f)
					return;  // not a point index this code was written for
				lf.pts[k] = (int)f;
			}
			lf.corner[0] = bx.point_top_left_index;
			lf.corner[1] = bx.point_top_right_index;
			lf.corner[2] = bx.point_bot_left_index;
			lf.corner[3] = bx.point_bot_right_index;
			lf.grid = bx.grid_index;
		}
	}
	fs_static_surface_set = false;
	fs_g_cache.clear();
	fs_pair_leaves.assign(O, 0);
	fs_pair_bits.assign(O, vector<unsigned long long>());
	fs_pair_set.clear();
	fs_nodes.assign(O, vector<FsNode>());
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		fs_nodes[o].resize(obj->nodes.size());
		for (size_t k = 0; k < obj->nodes.size(); k++) {
			const BBTreeNode& src = obj->nodes[k];
			FsNode& dst = fs_nodes[o][k];
			dst.a = src.a_index;
			dst.b = src.b_index;
			dst.boxel = src.boxel_index;
			dst.leaf = src.is_leaf ? 1 : 0;
			dst.g = (src.is_leaf && fs_boxel_static[o][src.boxel_index]) ? 1 : 0;
		}
	}
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		int L = obj->surface_boxels_index.size();
		if (fs_object_static[o] || L < 2 || L > 2048 || (int)obj->nodes.size() < L)
			continue;
		bool leaves_first = true;
		for (int i = 0; i < L; i++)
			leaves_first = leaves_first && obj->nodes[i].is_leaf;
		if (!leaves_first)
			continue;
		fs_pair_leaves[o] = L;
		fs_pair_bits[o].assign(((size_t)L * L + 63) / 64, 0ull);
	}

	// start from the flag state stock leaves before its first substep clears everything
	while ((int)point_is_colliding->size() < N)
		point_is_colliding->push_back(false);
	for (int p = 0; p < N; p++)
		point_is_colliding->at(p) = false;
	for (int e = 0; e < E; e++)
		edges->at(e).isColliding = false;
	fs_dirty_points.clear();
	fs_dirty_edges.clear();
	fs_static_flag_points.clear();
	fs_static_flag_edges.clear();
	fs_static_negative_zero = false;
	fs_enabled = true;
}

// ---------------------------------------------------------------------------------------------
// collisions

void PhysicsEngine::fs_refresh_static() {
	const int N = pos->cols();
	const double* P = pos->data();
	const double* V = vel->data();
	const size_t ng = fs_g_points.size();
	bool changed = fs_g_cache.size() != 4 * ng;
	if (!changed) {
		const double* c = fs_g_cache.data();
		for (size_t k = 0; k < ng; k++) {
			int p = fs_g_points[k];
			if (std::memcmp(c + 4 * k, P + 2 * p, 2 * sizeof(double)) != 0 ||
				std::memcmp(c + 4 * k + 2, V + 2 * p, 2 * sizeof(double)) != 0) {
				changed = true;
				break;
			}
		}
	}
	if (!changed)
		return;
	fs_g_cache.resize(4 * ng);
	for (size_t k = 0; k < ng; k++) {
		int p = fs_g_points[k];
		std::memcpy(fs_g_cache.data() + 4 * k, P + 2 * p, 2 * sizeof(double));
		std::memcpy(fs_g_cache.data() + 4 * k + 2, V + 2 * p, 2 * sizeof(double));
	}
	const int O = objects->size();
	for (int o = 0; o < O; o++)
		if (fs_object_static[o]) {
			objects->at(o)->recompute_bbs(*pos);
			fs_copy_boxes(o);
		}

	// a fixed point holding -0.0 becomes +0.0 when stock adds its masked RK4 update (x + 0.0)
	fs_static_negative_zero = false;
	for (size_t k = 0; k < fs_g2_points.size(); k++) {
		int p = fs_g2_points[k];
		for (int r = 0; r < 2; r++) {
			double x = P[2 * p + r], v = V[2 * p + r];
			if ((x == 0.0 && std::signbit(x)) || (v == 0.0 && std::signbit(v)))
				fs_static_negative_zero = true;
		}
	}

	// the flags that the skipped (all-G) pairs set; their forces act on G points only: discarded
	Matrix<double, 2, Dynamic> saved_forces;
	saved_forces.swap(collision_forces);
	collision_forces = MatrixXd::Zero(2, N);
	vector<int> saved_points, saved_edges;
	saved_points.swap(fs_dirty_points);
	saved_edges.swap(fs_dirty_edges);
	for (int i = 0; i < O; i++) {
		for (int j = i; j < O; j++) {
			fs_resolve_object_collisions(i, j, true);
		}
	}
	fs_static_flag_points.swap(fs_dirty_points);
	fs_static_flag_edges.swap(fs_dirty_edges);
	fs_dirty_points.swap(saved_points);
	fs_dirty_edges.swap(saved_edges);
	collision_forces.swap(saved_forces);
}

void PhysicsEngine::fs_resolve_collisions() {
	const int N = pos->cols();
	const int O = objects->size();

	for (int i = 0; i < O; i++)
		if (!fs_object_static[i]) {
			objects->at(i)->recompute_bbs(*pos);
			fs_copy_boxes(i);
#ifdef FS_PROFILE
			FP_COUNT(FC_REFIT_NODES, fs_nodes[i].size());
			const int base = fp_refit.size() / 5;
			if (fp_record)
				for (size_t k = 0; k < fs_nodes[i].size(); k++) {
					const FsNode& nd = fs_nodes[i][k];
					if (nd.leaf) {
						const Boxel& bx = objects->at(i)->boxels[nd.boxel];
						int v[5] = {-1, bx.point_top_left_index, bx.point_top_right_index, bx.point_bot_left_index, bx.point_bot_right_index};
						fp_refit.insert(fp_refit.end(), v, v + 5);
					} else {
						int v[5] = {-2, base + nd.a, base + nd.b, 0, 0};
						fp_refit.insert(fp_refit.end(), v, v + 5);
					}
				}
#endif
		}
	// forget last substep's "no point inside" marks (the bits set, by list)
	for (size_t k = 0; k < fs_pair_set.size(); k++)
		fs_pair_bits[fs_pair_set[k].first][fs_pair_set[k].second >> 6] = 0ull;
	fs_pair_set.clear();

	// visualization only: stock clears every surface boxel's flag and its traversal sets each one
	// again (every leaf meets itself); last substep's point and edge flags are cleared by list
	// (a static object's flags are all true after every substep: stock clears them and its walk of
	// the object's self-pair sets each again; here they are set once per layout, below, and nothing
	// else clears them)
	for (int i = 0; i < O; i++) {
		if (fs_object_static[i])
			continue;
		SimObject* obj = objects->at(i);
		for (int j = 0; j < obj->surface_boxels_index.size(); j++)
			obj->boxels[obj->surface_boxels_index[j]].is_colliding = false;
	}
	for (size_t k = 0; k < fs_dirty_points.size(); k++)
		point_is_colliding->at(fs_dirty_points[k]) = false;
	for (size_t k = 0; k < fs_dirty_edges.size(); k++)
		edges->at(fs_dirty_edges[k]).isColliding = false;
	fs_dirty_points.clear();
	fs_dirty_edges.clear();

	fs_refresh_static();
	FP_MARK(FP_REFIT);
	// (listed as dirty unconditionally: the refresh above may have set them already)
	for (size_t k = 0; k < fs_static_flag_points.size(); k++) {
		point_is_colliding->at(fs_static_flag_points[k]) = true;
		fs_dirty_points.push_back(fs_static_flag_points[k]);
	}
	for (size_t k = 0; k < fs_static_flag_edges.size(); k++) {
		edges->at(fs_static_flag_edges[k]).isColliding = true;
		fs_dirty_edges.push_back(fs_static_flag_edges[k]);
	}
	for (int i = 0; i < O && !fs_static_surface_set; i++) {
		if (!fs_object_static[i])
			continue;
		SimObject* obj = objects->at(i);
		for (int j = 0; j < obj->surface_boxels_index.size(); j++)
			obj->boxels[obj->surface_boxels_index[j]].is_colliding = true;
	}
	fs_static_surface_set = true;

	if (collision_forces.cols() != N)
		collision_forces.resize(2, N);
	collision_forces.setZero();
	fs_self_count.assign(O, 0);
	for (int i = 0; i < O; i++) {
		for (int j = i; j < O; j++) {
			if (fs_object_static[i] && fs_object_static[j])
				continue;
			fs_resolve_object_collisions(i, j, false);
		}
	}
}

// the bounding boxes and areas of object o's tree nodes, as recompute_bbs just left them
void PhysicsEngine::fs_copy_boxes(int o) {
	SimObject* obj = objects->at(o);
	FsNode* dst = fs_nodes[o].data();
	const size_t n = fs_nodes[o].size();
	for (size_t k = 0; k < n; k++) {
		const BoundingBox& bb = obj->nodes[k].bbox;
		dst[k].x0 = bb.min_pos[0];
		dst[k].y0 = bb.min_pos[1];
		dst[k].x1 = bb.max_pos[0];
		dst[k].y1 = bb.max_pos[1];
		dst[k].area = (bb.max_pos[0] - bb.min_pos[0]) * (bb.max_pos[1] - bb.min_pos[1]);  // BoundingBox::area
	}
}

// stock resolve_object_collisions(object_a, object_b) from the roots, on the compact copy of the trees
// (fs_nodes: the same boxes, areas and children, so the same recursion); only_static: visit just the
// leaf pairs of two all-G boxels, otherwise just the others
void PhysicsEngine::fs_resolve_object_collisions(int ia, int ib, bool only_static) {
	FsPairWalk w;
	w.A = fs_nodes[ia].data();
	w.B = fs_nodes[ib].data();
	w.object_a = objects->at(ia);
	w.object_b = objects->at(ib);
	w.LA = fs_leaves[ia].data();
	w.LB = fs_leaves[ib].data();
	w.ia = ia;
	w.only_static = only_static;
	w.same = ia == ib;
	w.count_self = !only_static && w.same && w.object_a->is_robot;
	w.L = (!only_static && w.same) ? fs_pair_leaves[ia] : 0;
	w.bits = w.L > 0 ? fs_pair_bits[ia].data() : nullptr;
	fs_walk(w, w.object_a->tree_root, w.object_b->tree_root);
}

void PhysicsEngine::fs_walk(const FsPairWalk& w, int an, int bn) {
	const FsNode& a_node = w.A[an];
	const FsNode& b_node = w.B[bn];
#ifdef FS_PROFILE
	FP_COUNT(FC_NODE_PAIRS, 1);
	if (fp_record && !w.only_static) {
		fp_pairs.push_back(&a_node.x0);
		fp_pairs.push_back(&b_node.x0);
	}
#endif

	// BoundingBox::in: its "+ F_ERROR_TOL" adds 0.0, which changes no comparison
	if (a_node.x0 > b_node.x1 || a_node.x1 < b_node.x0 || a_node.y0 > b_node.y1 || a_node.y1 < b_node.y0)
		return;

	if (a_node.leaf && b_node.leaf) {
		FP_COUNT(FC_LEAF_PAIRS, 1);
		SimObject* object_a = w.object_a;
		SimObject* object_b = w.object_b;
		if (w.count_self) {
			// stock count_object_self_collisions' leaf test: distinct, non-adjacent grid cells
			const int g1 = w.LA[a_node.boxel].grid;
			const int g2 = w.LB[b_node.boxel].grid;
			if (g1 != g2) {
				const int gw = object_a->grid_w;
				if (!(abs(g1 % gw - g2 % gw) < 1.001 && abs(g1 / gw - g2 / gw) < 1.001))
					fs_self_count[w.ia]++;
			}
		}
		object_a->boxels[a_node.boxel].is_colliding = true;
		object_b->boxels[b_node.boxel].is_colliding = true;
		bool both_static = a_node.g && b_node.g;
		if (both_static != w.only_static)
			return;
		// a boxel against itself: all its points are its own neighbours, nothing happens
		if (w.same && a_node.boxel == b_node.boxel)
			return;
		// an object against itself visits each leaf pair twice, (A, B) and (B, A); positions do not
		// change during the traversal, so when the first visit found no point inside the other
		// boxel, the second would find none either and add nothing
		if (w.L > 0 && an < w.L && bn < w.L) {
			const size_t key = (size_t)std::min(an, bn) * w.L + std::max(an, bn);
			unsigned long long& word = w.bits[key >> 6];
			const unsigned long long bit = 1ull << (key & 63);
			if (word & bit)
				return;
			fs_hit = false;
			fs_resolve_boxel_collisions(&object_a->boxels[a_node.boxel], &object_b->boxels[b_node.boxel],
			                            w.LA[a_node.boxel], w.LB[b_node.boxel]);
			fs_resolve_boxel_collisions(&object_b->boxels[b_node.boxel], &object_a->boxels[a_node.boxel],
			                            w.LB[b_node.boxel], w.LA[a_node.boxel]);
			if (!fs_hit) {
				word |= bit;
				fs_pair_set.emplace_back(w.ia, key);
			}
			return;
		}
		fs_resolve_boxel_collisions(&object_a->boxels[a_node.boxel], &object_b->boxels[b_node.boxel],
		                            w.LA[a_node.boxel], w.LB[b_node.boxel]);
		fs_resolve_boxel_collisions(&object_b->boxels[b_node.boxel], &object_a->boxels[a_node.boxel],
		                            w.LB[b_node.boxel], w.LA[a_node.boxel]);
		return;
	}

	if (a_node.leaf || (!b_node.leaf && a_node.area < b_node.area)) {
		fs_walk(w, an, b_node.a);
		fs_walk(w, an, b_node.b);
	}
	else {
		fs_walk(w, a_node.a, bn);
		fs_walk(w, a_node.b, bn);
	}
}

// Boxel::point_in_boxel, same arithmetic, without the Eigen temporaries; c: the corners (tl, tr, bl, br)
static inline bool fs_point_in_boxel(const double* P, const int* c4, double px, double py) {
	double tlx = P[2 * c4[0]] - px, tly = P[2 * c4[0] + 1] - py;
	double trx = P[2 * c4[1]] - px, tr_y = P[2 * c4[1] + 1] - py;
	double blx = P[2 * c4[2]] - px, bly = P[2 * c4[2] + 1] - py;
	double brx = P[2 * c4[3]] - px, bry = P[2 * c4[3] + 1] - py;

	//Triangle: TL --> TR --> BR
	double a = tlx * tr_y - tly * trx;
	double b = trx * bry - tr_y * brx;
	double c = brx * tly - bry * tlx;

	double tol = 0.0f;

	if (c*a >= 0.0f - tol && c*b >= 0.0f - tol)
		return true;

	//Triangle: TL <-- BR <-- BL
	double d = tlx * bly - tly * blx;
	double e = blx * bry - bly * brx;

	return (c*d >= 0.0f - tol && c*e >= 0.0f - tol);
}

// stock resolve_boxel_collisions: each point of main (in Boxel::points' order) that is not one of
// ref's, tested against ref; lm, lr: the two voxels' fs_leaves entries (the same indices as ints)
void PhysicsEngine::fs_resolve_boxel_collisions(Boxel* main, Boxel* ref, const FsLeaf& lm, const FsLeaf& lr) {

	const double* P = pos->data();
	FP_COUNT(FC_BOXEL_TESTS, 1);
	for (int i = 0; i < 4; i++) {
		const int p = lm.pts[i];
		if (p == lr.pts[0] || p == lr.pts[1] || p == lr.pts[2] || p == lr.pts[3])
			continue;  // a neighbour
#ifdef FS_PROFILE
		FP_COUNT(FC_POINT_TESTS, 1);
		if (fp_record) {
			int v[5] = {p, lr.corner[0], lr.corner[1], lr.corner[2], lr.corner[3]};
			fp_tests.insert(fp_tests.end(), v, v + 5);
		}
#endif
		if (fs_point_in_boxel(P, lr.corner, P[2 * p], P[2 * p + 1])) {
			FP_COUNT(FC_POINT_HITS, 1);
			fs_hit = true;
			if (!point_is_colliding->at(p)) {
				point_is_colliding->at(p) = true;
				fs_dirty_points.push_back(p);
			}
			fs_resolve_point_boxel_collisions(p, main, ref);
		}
	}
}

void PhysicsEngine::fs_resolve_point_boxel_collisions(int p_index, Boxel* main, Boxel* ref) {
	int main_edges_index[8];
	int n_main = 0;

	if (p_index == main->point_top_left_index) {
		main_edges_index[n_main++] = main->edge_top_index;
		main_edges_index[n_main++] = main->edge_left_index;
	}
	if (p_index == main->point_top_right_index) {
		main_edges_index[n_main++] = main->edge_top_index;
		main_edges_index[n_main++] = main->edge_right_index;
	}
	if (p_index == main->point_bot_left_index) {
		main_edges_index[n_main++] = main->edge_bot_index;
		main_edges_index[n_main++] = main->edge_left_index;
	}
	if (p_index == main->point_bot_right_index) {
		main_edges_index[n_main++] = main->edge_bot_index;
		main_edges_index[n_main++] = main->edge_right_index;
	}

	int ref_edges_index[4];
	double ref_edges_score[4];
	int n_ref = 0;

	for (int i = 0; i < ref->edges.size(); i++) {

		if (!edges->at(ref->edges[i]).isOnSurface)
			continue;

		bool is_edge_viable = false;
		for (int j = 0; j < n_main; j++) {
			if (get_intersecting(main_edges_index[j], ref->edges[i])) {
				is_edge_viable = true;
				break;
			}
		}

		if (is_edge_viable) {
			ref_edges_index[n_ref] = ref->edges[i];
			ref_edges_score[n_ref] = dist_point_edge(p_index, ref->edges[i]);
			n_ref++;
		}
	}

	if (n_ref == 0)
		return;
#ifdef FS_PROFILE
	FP_COUNT(FC_CONTACTS, 1);
	FP_COUNT(FC_CANDIDATES, n_ref);
	if (fp_record) {
		fp_contacts.push_back(p_index);
		fp_contacts.push_back(0);  // edge filled below
		fp_contacts.push_back(0);
		fp_contacts.push_back(n_ref);
		for (int i = 0; i < n_ref; i++) {
			fp_contacts.push_back(edges->at(ref_edges_index[i]).a_index);
			fp_contacts.push_back(edges->at(ref_edges_index[i]).b_index);
		}
	}
#endif

	int index_of_min_dist = 0;
	double min_dist = ref_edges_score[0];

	for (int i = 0; i < n_ref; i++) {
		if (ref_edges_score[i] < min_dist) {
			min_dist = ref_edges_score[i];
			index_of_min_dist = i;
		}
	}

	int edge_index = ref_edges_index[index_of_min_dist];
	Edge& edge = edges->at(edge_index);
#ifdef FS_PROFILE
	if (fp_record) {
		fp_contacts[fp_contacts.size() - 2 * n_ref - 3] = edge.a_index;
		fp_contacts[fp_contacts.size() - 2 * n_ref - 2] = edge.b_index;
	}
#endif
	if (!edge.isColliding) {
		edge.isColliding = true;
		fs_dirty_edges.push_back(edge_index);
	}

	Vector2d normal_force = edge.get_normal(*pos) * collision_const_obj * (collision_base_dist_additive + min_dist);

	Vector2d normal = edge.get_normal(*pos);
	Vector2d unit_norm = normal.normalized();

	int a_point = edge.a_index;
	int b_point = edge.b_index;

	Vector2d vel_additive1 = unit_norm * (-1) * (unit_norm.x() * vel_true->col(p_index).x() + unit_norm.y() * vel_true->col(p_index).y()) * collision_vel_damping;
	Vector2d vel_additive2 = unit_norm * (1) * (unit_norm.x() * vel_true->col(a_point).x() + unit_norm.y() * vel_true->col(a_point).y()) * collision_vel_damping;
	Vector2d vel_additive3 = unit_norm * (1) * (unit_norm.x() * vel_true->col(b_point).x() + unit_norm.y() * vel_true->col(b_point).y()) * collision_vel_damping;

	collision_forces.col(p_index) += normal_force + vel_additive1;
	collision_forces.col(a_point) -= normal_force / 2 + vel_additive2 / 2;
	collision_forces.col(b_point) -= normal_force / 2 + vel_additive3 / 2;

	Vector2d unit_tangent = normal.normalized();
	unit_tangent = Vector2d(-unit_tangent.y(), unit_tangent.x());

	double projected_vel_mag = unit_tangent.x() * vel_true->col(p_index).x() + unit_tangent.y() * vel_true->col(p_index).y();
	double normal_force_mag = normal_force.norm();

	if (projected_vel_mag < 0) {
		projected_vel_mag *= -1;
		unit_tangent *= -1;
	}

	Vector2d friction_force = friction_const * unit_tangent * (-1) * dynamic_friction_const *  normal_force_mag * tanh(projected_vel_mag / (dynamic_friction_const *  normal_force_mag));
	collision_forces.col(p_index) += friction_force;
	collision_forces.col(a_point) -= friction_force / 2;
	collision_forces.col(b_point) -= friction_force / 2;
}

// ---------------------------------------------------------------------------------------------
// springs and integration on the compact point set

void PhysicsEngine::fs_update_actuators() {
	double convergence_factor = 0.006;
	const int m = fs_edges12.size();
	const double* P = pos->data();
	int j = 0;
#ifdef FS_SSE2
	const double* goal = length_eq_goal->data();
	double* leq = length_eq->data();
	const __m128d conv = _mm_set1_pd(convergence_factor);
	for (; j + 1 < m; j += 2) {  // two springs in SSE2 lanes, the scalar loop's operations
		const int e0 = fs_edges12[j], e1 = fs_edges12[j + 1];
		const int a0 = (*a_index)[e0], b0 = (*b_index)[e0], a1 = (*a_index)[e1], b1 = (*b_index)[e1];
		__m128d qx = _mm_sub_pd(_mm_set_pd(P[2 * a1], P[2 * a0]), _mm_set_pd(P[2 * b1], P[2 * b0]));
		__m128d qy = _mm_sub_pd(_mm_set_pd(P[2 * a1 + 1], P[2 * a0 + 1]), _mm_set_pd(P[2 * b1 + 1], P[2 * b0 + 1]));
		__m128d dist = _mm_sqrt_pd(_mm_add_pd(_mm_mul_pd(qx, qx), _mm_mul_pd(qy, qy)));
		__m128d additive = _mm_mul_pd(_mm_sub_pd(_mm_set_pd(goal[e1], goal[e0]), dist), conv);
		__m128d value = _mm_add_pd(dist, additive);
		_mm_storel_pd(leq + e0, value);
		_mm_storeh_pd(leq + e1, value);
		_mm_storeu_pd(fs_length_eq.data() + j, value);
	}
#endif
	for (; j < m; j++) {
		int e = fs_edges12[j];
		int a = (*a_index)[e], b = (*b_index)[e];
		double qx = P[2 * a] - P[2 * b];
		double qy = P[2 * a + 1] - P[2 * b + 1];
		double dist = std::sqrt(qx * qx + qy * qy);
		double additive = ((*length_eq_goal)[e] - dist) * convergence_factor;
		double value = dist + additive;
		(*length_eq)[e] = value;
		fs_length_eq[j] = value;
	}
}

// the velocity half of stock's get_pos_vel_slope(...) * dt at state s, for the points in `active`
// (compact indices), from the springs `sel` (indices into the spring lists; null: all of them)
void PhysicsEngine::fs_forces(vector<double>* s, vector<double>* k, const vector<int>& active, const vector<int>* sel, double dt) {
	const double* sx = s[0].data();
	const double* sy = s[1].data();
	const double* svx = s[2].data();
	const double* svy = s[3].data();
	double* fx = fs_fx.data();
	double* fy = fs_fy.data();
	double* qx = fs_qx.data();
	double* qy = fs_qy.data();
	const int* ca = fs_ca12.data();
	const int* cb = fs_cb12.data();
	const double* leq = fs_length_eq.data();
	const double* ks = fs_spring_const.data();
	const int na = active.size();
	const int* act = active.data();

	for (int t = 0; t < na; t++) {
		fx[act[t]] = 0.0;
		fy[act[t]] = 0.0;
	}
	const int m = sel ? (int)sel->size() : (int)fs_edges12.size();
	const int* sl = sel ? sel->data() : nullptr;
	// two springs per iteration in SSE2 lanes: the same correctly rounded operations in the same
	// order as the scalar expression below (sqrt and division are the cost; packed, two for one)
	int t = 0;
#ifdef FS_SSE2
	for (; t + 1 < m; t += 2) {
		const int j0 = sl ? sl[t] : t, j1 = sl ? sl[t + 1] : t + 1;
		const int a0 = ca[j0], a1 = ca[j1], b0 = cb[j0], b1 = cb[j1];
		__m128d vx = _mm_sub_pd(_mm_set_pd(sx[a1], sx[a0]), _mm_set_pd(sx[b1], sx[b0]));
		__m128d vy = _mm_sub_pd(_mm_set_pd(sy[a1], sy[a0]), _mm_set_pd(sy[b1], sy[b0]));
		__m128d dist = _mm_sqrt_pd(_mm_add_pd(_mm_mul_pd(vx, vx), _mm_mul_pd(vy, vy)));
		__m128d mag = _mm_div_pd(_mm_mul_pd(_mm_sub_pd(dist, _mm_set_pd(leq[j1], leq[j0])),
		                                    _mm_set_pd(ks[j1], ks[j0])), dist);
		__m128d ox = _mm_mul_pd(vx, mag), oy = _mm_mul_pd(vy, mag);
		_mm_storel_pd(qx + j0, ox);
		_mm_storeh_pd(qx + j1, ox);
		_mm_storel_pd(qy + j0, oy);
		_mm_storeh_pd(qy + j1, oy);
	}
#endif
	for (; t < m; t++) {
		int j = sl ? sl[t] : t;
		double vx = sx[ca[j]] - sx[cb[j]];
		double vy = sy[ca[j]] - sy[cb[j]];
		double dist = std::sqrt(vx * vx + vy * vy);
		double mag = (dist - leq[j]) * ks[j] / dist;
		qx[j] = vx * mag;
		qy[j] = vy * mag;
	}
	// a G1 end of a spring collects a force nobody reads; its slot is not in `active`
	for (int t = 0; t < m; t++) {
		int j = sl ? sl[t] : t;
		fx[ca[j]] -= qx[j];
		fy[ca[j]] -= qy[j];
	}
	for (int t = 0; t < m; t++) {
		int j = sl ? sl[t] : t;
		fx[cb[j]] += qx[j];
		fy[cb[j]] += qy[j];
	}

	const double drag = -viscous_drag;
	const double grav = -gravity;
	const double ground = -collision_const_ground;
	const double friction_scale = (-10 * dynamic_friction_const);
	const double* cf = collision_forces.data();
	const int* gp = fs_points.data();
	const double* mx = fs_mass_x.data();
	const double* my = fs_mass_y.data();
	const double* mg = fs_mass_g.data();
	double* kvx = k[2].data();
	double* kvy = k[3].data();
	for (int t = 0; t < na; t++) {
		int i = act[t];
		double px = fx[i] + svx[i] * drag;
		double py = fy[i] + svy[i] * drag;
		py += mg[i] * grav;
		px += cf[2 * gp[i]];
		py += cf[2 * gp[i] + 1];
		bool colliding = sy[i] < 0;
		FP_COUNT(FC_GROUND, colliding ? 1 : 0);
		double normal_force = (colliding ? sy[i] : 0.0) * ground;
		py += normal_force;
		double friction = colliding ? std::tanh(svx[i] * normal_force * dynamic_friction_const) : 0.0;
		px += friction_scale * (normal_force * friction);
		kvx[i] = (px / mx[i]) * dt;
		kvy[i] = (py / my[i]) * dt;
	}
}

void PhysicsEngine::fs_step_rk4(double dt) {
	const int n = fs_points.size();
	double* P = pos->data();
	double* V = vel->data();
	const int* gp = fs_points.data();
	vector<double>* S = fs_state;
	vector<double>* D = fs_stage;
	for (int i = 0; i < n; i++) {
		int p = gp[i];
		S[0][i] = P[2 * p];
		S[1][i] = P[2 * p + 1];
		S[2][i] = V[2 * p];
		S[3][i] = V[2 * p + 1];
	}
	const vector<int>& a12 = fs_active12;
	const vector<int>& a34 = fs_active34;
	vector<double>* k1 = fs_k[0];
	vector<double>* k2 = fs_k[1];
	vector<double>* k3 = fs_k[2];
	vector<double>* k4 = fs_k[3];

	// k1 at the committed state: position slope of every compact point, forces on M and F
	for (int i = 0; i < n; i++) {
		k1[0][i] = S[2][i] * dt;
		k1[1][i] = S[3][i] * dt;
	}
	fs_forces(S, k1, a12, nullptr, dt);
	// stage 2: positions of every compact point (F's springs read G1), velocities of M and F
	for (int c = 0; c < 2; c++)
		for (int i = 0; i < n; i++)
			D[c][i] = S[c][i] + k1[c][i] * 0.5;
	for (int c = 2; c < 4; c++)
		for (size_t t = 0; t < a12.size(); t++) {
			int i = a12[t];
			D[c][i] = S[c][i] + k1[c][i] * 0.5;
		}
	for (size_t t = 0; t < a12.size(); t++) {
		int i = a12[t];
		k2[0][i] = D[2][i] * dt;
		k2[1][i] = D[3][i] * dt;
	}
	fs_forces(D, k2, a12, nullptr, dt);
	// stage 3: M and F (F's stage 3 and 4 positions are what its stage 1 and 2 forces make them)
	for (int c = 0; c < 4; c++)
		for (size_t t = 0; t < a12.size(); t++) {
			int i = a12[t];
			D[c][i] = S[c][i] + k2[c][i] * 0.5;
		}
	for (size_t t = 0; t < a12.size(); t++) {
		int i = a12[t];
		k3[0][i] = D[2][i] * dt;
		k3[1][i] = D[3][i] * dt;
	}
	fs_forces(D, k3, a34, &fs_sel34, dt);
	// stage 4: positions of M and F, velocities of M
	for (int c = 0; c < 2; c++)
		for (size_t t = 0; t < a12.size(); t++) {
			int i = a12[t];
			D[c][i] = S[c][i] + k3[c][i];
		}
	for (int c = 2; c < 4; c++)
		for (size_t t = 0; t < a34.size(); t++) {
			int i = a34[t];
			D[c][i] = S[c][i] + k3[c][i];
		}
	for (size_t t = 0; t < a34.size(); t++) {
		int i = a34[t];
		k4[0][i] = D[2][i] * dt;
		k4[1][i] = D[3][i] * dt;
	}
	fs_forces(D, k4, a34, &fs_sel34, dt);

	// apply: the RK4 combination on M, the masked (+0.0) update on fixed points
	for (int c = 0; c < 4; c++) {
		double* out = c < 2 ? P : V;
		const int row = c & 1;
		for (size_t t = 0; t < a34.size(); t++) {
			int i = a34[t];
			double update = (k1[c][i] + 2 * k2[c][i] + 2 * k3[c][i] + k4[c][i]) / 6;
			out[2 * gp[i] + row] += update;
		}
		for (size_t t = 0; t < fs_fixed_compact.size(); t++)
			out[2 * gp[fs_fixed_compact[t]] + row] += 0.0;
	}
	if (fs_static_negative_zero) {
		for (size_t t = 0; t < fs_g2_points.size(); t++) {
			int p = fs_g2_points[t];
			P[2 * p] += 0.0;
			P[2 * p + 1] += 0.0;
			V[2 * p] += 0.0;
			V[2 * p + 1] += 0.0;
		}
		fs_static_negative_zero = false;
	}
}

void PhysicsEngine::fs_resolve_edge_constraints() {

	double thresh_diff = 0.25;
	double thresh_diff_rigid = 0.03;

	// springs with both ends fixed move nothing (their corrections are masked to 0.0, and no fixed
	// coordinate is -0.0 after fs_step_rk4), so only the springs touching M points are visited
	const int m = fs_sel34.size();
	double* P = pos->data();
	double* cx = fs_qx.data();
	double* cy = fs_qy.data();
	// two springs per iteration in SSE2 lanes, the scalar loop's operations and selections exactly
	// (a branch not taken leaves +0.0, which the mask's zero bits are)
	int t = 0;
#ifdef FS_SSE2
	const double* il = init_length_eq->data();
	const __m128d over = _mm_set1_pd(1 + thresh_diff), under = _mm_set1_pd(1 - thresh_diff);
	const __m128d two = _mm_set1_pd(2.0), eight = _mm_set1_pd(0.8);
	for (; t + 1 < m; t += 2) {
		const int e0 = fs_edges12[fs_sel34[t]], e1 = fs_edges12[fs_sel34[t + 1]];
		const int a0 = (*a_index)[e0], b0 = (*b_index)[e0], a1 = (*a_index)[e1], b1 = (*b_index)[e1];
		__m128d vx = _mm_sub_pd(_mm_set_pd(P[2 * a1], P[2 * a0]), _mm_set_pd(P[2 * b1], P[2 * b0]));
		__m128d vy = _mm_sub_pd(_mm_set_pd(P[2 * a1 + 1], P[2 * a0 + 1]), _mm_set_pd(P[2 * b1 + 1], P[2 * b0 + 1]));
		__m128d dist = _mm_sqrt_pd(_mm_add_pd(_mm_mul_pd(vx, vx), _mm_mul_pd(vy, vy)));
		__m128d init = _mm_set_pd(il[e1], il[e0]);
		__m128d d2 = _mm_mul_pd(dist, two);
		__m128d mag_over = _mm_div_pd(_mm_sub_pd(dist, _mm_mul_pd(init, over)), d2);
		__m128d mag_under = _mm_div_pd(_mm_sub_pd(dist, _mm_mul_pd(init, under)), d2);
		__m128d stress = _mm_div_pd(dist, init);
		__m128d is_over = _mm_cmpgt_pd(stress, over), is_under = _mm_cmplt_pd(stress, under);
		__m128d ox = _mm_and_pd(is_over, _mm_mul_pd(vx, mag_over));
		__m128d oy = _mm_and_pd(is_over, _mm_mul_pd(vy, mag_over));
		__m128d ux = _mm_and_pd(is_under, _mm_mul_pd(vx, mag_under));
		__m128d uy = _mm_and_pd(is_under, _mm_mul_pd(vy, mag_under));
		__m128d rx = _mm_mul_pd(_mm_add_pd(ox, ux), eight), ry = _mm_mul_pd(_mm_add_pd(oy, uy), eight);
		_mm_storel_pd(cx + t, rx);
		_mm_storeh_pd(cx + t + 1, rx);
		_mm_storel_pd(cy + t, ry);
		_mm_storeh_pd(cy + t + 1, ry);
	}
#endif
	for (; t < m; t++) {
		int e = fs_edges12[fs_sel34[t]];
		int a = (*a_index)[e], b = (*b_index)[e];
		double vx = P[2 * a] - P[2 * b];
		double vy = P[2 * a + 1] - P[2 * b + 1];
		double dist = std::sqrt(vx * vx + vy * vy);
		double init = (*init_length_eq)[e];
		double additive_mag_overshoot = (dist - init * (1 + thresh_diff)) / (dist * 2);
		double additive_mag_undershoot = (dist - init * (1 - thresh_diff)) / (dist * 2);
		double stress = dist / init;
		double ox = 0.0, oy = 0.0, ux = 0.0, uy = 0.0;
		if (stress > (1 + thresh_diff)) {
			ox = vx * additive_mag_overshoot;
			oy = vy * additive_mag_overshoot;
		}
		if (stress < (1 - thresh_diff)) {
			ux = vx * additive_mag_undershoot;
			uy = vy * additive_mag_undershoot;
		}
		cx[t] = (ox + ux) * 0.8;
		cy[t] = (oy + uy) * 0.8;
	}
	for (t = 0; t < m; t++) {
		int a = (*a_index)[fs_edges12[fs_sel34[t]]];
		P[2 * a] -= (*fixed)(0, a) ? 0.0 : cx[t];
		P[2 * a + 1] -= (*fixed)(1, a) ? 0.0 : cy[t];
	}
	for (t = 0; t < m; t++) {
		int b = (*b_index)[fs_edges12[fs_sel34[t]]];
		P[2 * b] += (*fixed)(0, b) ? 0.0 : cx[t];
		P[2 * b + 1] += (*fixed)(1, b) ? 0.0 : cy[t];
	}

	for (int i = 0; i < objects->size(); i++) {
		if (!fs_object_rigid[i])
			continue;  // no rigid voxel
		for (int j = 0; j < objects->at(i)->boxels.size(); j++) {

			Boxel* current = &objects->at(i)->boxels.at(j);

			if (current->cell_type != CELL_RIGID)
				continue;

			for (int k = 0; k < current->edges.size(); k++) {

				int edge_index = current->edges(k);
				Vector2d vec_q_to_p = pos->col(edges->at(edge_index).a_index) - pos->col(edges->at(edge_index).b_index);
				double dist = vec_q_to_p.norm();

				double additive_mag_overshoot = (dist - (*init_length_eq)(0, edge_index)*(1 + thresh_diff_rigid)) / (dist * 2);
				double additive_mag_undershoot = (dist - (*init_length_eq)(0, edge_index)*(1 - thresh_diff_rigid)) / (dist * 2);

				Vector2d overshoot_correction = vec_q_to_p;
				overshoot_correction *= additive_mag_overshoot;

				Vector2d undershoot_correction = vec_q_to_p;
				undershoot_correction *= additive_mag_undershoot;

				double stress = dist / (*init_length_eq)(0, edge_index);

				if (stress < (1 + thresh_diff_rigid))
					overshoot_correction = Vector2d(0, 0);

				if (stress > (1 - thresh_diff_rigid))
					undershoot_correction = Vector2d(0, 0);

				pos->col(edges->at(edge_index).a_index) -= (overshoot_correction.matrix() + undershoot_correction.matrix())*0.5;
				pos->col(edges->at(edge_index).b_index) += (overshoot_correction.matrix() + undershoot_correction.matrix())*0.5;
			}
		}
	}
}


#ifdef FS_PROFILE
// The floor of this substep: its arithmetic replayed on flat arrays (see the FS_PROFILE block at
// the top).  Spring, point and RK4 operations are fs_update_actuators / fs_forces / fs_step_rk4's,
// on contiguous copies of the compact lists (no selection indirection); the broad phase is the
// four comparisons of each node pair the walk visited, read from the same boxes; the narrow phase
// is the point-in-boxel arithmetic of each test the walk made; a contact is its candidate edges'
// distances and the force arithmetic of resolve_point_boxel_collisions; the refit is the min/max of
// every node of the moving objects.  Nothing is written back to the simulation.
void PhysicsEngine::fp_floor(double dt) {
	double best[FP_NT];
	for (int k = 0; k < FP_NT; k++) best[k] = 1e300;
	double saved[FP_NT];
	std::memcpy(saved, fp_t, sizeof(fp_t));
	for (int rep = 0; rep < 3; rep++) {  // the fastest of three replays, part by part
		std::memset(fp_t, 0, sizeof(fp_t));
		fp_floor_once(dt);
		for (int k = FP_FLOOR_SPRINGS; k < FP_NT; k++) best[k] = std::min(best[k], fp_t[k]);
	}
	std::memcpy(fp_t, saved, sizeof(fp_t));
	for (int k = FP_FLOOR_SPRINGS; k < FP_NT; k++) fp_t[k] += best[k];
}

void PhysicsEngine::fp_floor_once(double dt) {
	const int n = fs_points.size();
	const int* gp = fs_points.data();
	const double* P = pos->data();
	const double* V = vel->data();
	const double* VT = vel_true->data();
	const int m12 = fs_edges12.size(), m34 = fs_sel34.size();
	std::vector<int> ca(m12 + m34), cb(m12 + m34);
	std::vector<double> leq(m12 + m34), ks(m12 + m34), goal(m12), init(m34);
	for (int j = 0; j < m12; j++) {
		ca[j] = fs_ca12[j]; cb[j] = fs_cb12[j]; leq[j] = fs_length_eq[j]; ks[j] = fs_spring_const[j];
		goal[j] = (*length_eq_goal)[fs_edges12[j]];
	}
	for (int t = 0; t < m34; t++) {
		int j = fs_sel34[t];
		ca[m12 + t] = fs_ca12[j]; cb[m12 + t] = fs_cb12[j]; leq[m12 + t] = fs_length_eq[j]; ks[m12 + t] = fs_spring_const[j];
		init[t] = (*init_length_eq)[fs_edges12[j]];
	}
	std::vector<double> S[4], D[4], K[4][4], fx(n), fy(n), qx(m12 + m34), qy(m12 + m34), cf(2 * n), out(4 * n);
	for (int c = 0; c < 4; c++) {
		S[c].resize(n);
		D[c].resize(n);
		for (int s = 0; s < 4; s++) K[s][c].assign(n, 0.0);
	}
	for (int i = 0; i < n; i++) {
		S[0][i] = P[2 * gp[i]]; S[1][i] = P[2 * gp[i] + 1]; S[2][i] = V[2 * gp[i]]; S[3][i] = V[2 * gp[i] + 1];
		cf[2 * i] = collision_forces.data()[2 * gp[i]]; cf[2 * i + 1] = collision_forces.data()[2 * gp[i] + 1];
	}
	const std::vector<int>& a12 = fs_active12;
	const std::vector<int>& a34 = fs_active34;
	const double drag = -viscous_drag, grav = -gravity, ground = -collision_const_ground;
	const double friction_scale = (-10 * dynamic_friction_const);
	double sink = 0.0;

	double t0 = fp_now();
	// actuators
	for (int j = 0; j < m12; j++) {
		double x = S[0][ca[j]] - S[0][cb[j]], y = S[1][ca[j]] - S[1][cb[j]];
		double dist = std::sqrt(x * x + y * y);
		leq[j] = dist + (goal[j] - dist) * 0.006;
	}
	auto forces = [&](std::vector<double>* s, std::vector<double>* k, const std::vector<int>& act, int j0, int m) {
		for (int i : act) { fx[i] = 0.0; fy[i] = 0.0; }
		int j = j0;
#ifdef FS_SSE2
		for (; j + 1 < j0 + m; j += 2) {
			__m128d vx = _mm_sub_pd(_mm_set_pd(s[0][ca[j + 1]], s[0][ca[j]]), _mm_set_pd(s[0][cb[j + 1]], s[0][cb[j]]));
			__m128d vy = _mm_sub_pd(_mm_set_pd(s[1][ca[j + 1]], s[1][ca[j]]), _mm_set_pd(s[1][cb[j + 1]], s[1][cb[j]]));
			__m128d dist = _mm_sqrt_pd(_mm_add_pd(_mm_mul_pd(vx, vx), _mm_mul_pd(vy, vy)));
			__m128d mag = _mm_div_pd(_mm_mul_pd(_mm_sub_pd(dist, _mm_loadu_pd(&leq[j])), _mm_loadu_pd(&ks[j])), dist);
			_mm_storeu_pd(&qx[j], _mm_mul_pd(vx, mag));
			_mm_storeu_pd(&qy[j], _mm_mul_pd(vy, mag));
		}
#endif
		for (; j < j0 + m; j++) {
			double vx = s[0][ca[j]] - s[0][cb[j]], vy = s[1][ca[j]] - s[1][cb[j]];
			double dist = std::sqrt(vx * vx + vy * vy);
			double mag = (dist - leq[j]) * ks[j] / dist;
			qx[j] = vx * mag; qy[j] = vy * mag;
		}
		for (j = j0; j < j0 + m; j++) { fx[ca[j]] -= qx[j]; fy[ca[j]] -= qy[j]; }
		for (j = j0; j < j0 + m; j++) { fx[cb[j]] += qx[j]; fy[cb[j]] += qy[j]; }
		for (int i : act) {
			double px = fx[i] + s[2][i] * drag, py = fy[i] + s[3][i] * drag;
			py += fs_mass_g[i] * grav;
			px += cf[2 * i];
			py += cf[2 * i + 1];
			bool colliding = s[1][i] < 0;
			double normal_force = (colliding ? s[1][i] : 0.0) * ground;
			py += normal_force;
			double friction = colliding ? std::tanh(s[2][i] * normal_force * dynamic_friction_const) : 0.0;
			px += friction_scale * (normal_force * friction);
			k[2][i] = (px / fs_mass_x[i]) * dt;
			k[3][i] = (py / fs_mass_y[i]) * dt;
		}
	};
	for (int i = 0; i < n; i++) { K[0][0][i] = S[2][i] * dt; K[0][1][i] = S[3][i] * dt; }
	forces(S, K[0], a12, 0, m12);
	for (int c = 0; c < 4; c++) for (int i = 0; i < n; i++) D[c][i] = S[c][i] + K[0][c][i] * 0.5;
	for (int i : a12) { K[1][0][i] = D[2][i] * dt; K[1][1][i] = D[3][i] * dt; }
	forces(D, K[1], a12, 0, m12);
	for (int c = 0; c < 4; c++) for (int i : a12) D[c][i] = S[c][i] + K[1][c][i] * 0.5;
	for (int i : a12) { K[2][0][i] = D[2][i] * dt; K[2][1][i] = D[3][i] * dt; }
	forces(D, K[2], a34, m12, m34);
	for (int c = 0; c < 4; c++) for (int i : a12) D[c][i] = S[c][i] + K[2][c][i];
	for (int i : a34) { K[3][0][i] = D[2][i] * dt; K[3][1][i] = D[3][i] * dt; }
	forces(D, K[3], a34, m12, m34);
	for (int c = 0; c < 4; c++)
		for (int i : a34)
			out[c * n + i] = S[c][i] + (K[0][c][i] + 2 * K[1][c][i] + 2 * K[2][c][i] + K[3][c][i]) / 6;
	// edge constraints on the new positions
	for (int t = 0; t < m34; t++) {
		int j = m12 + t;
		double vx = out[ca[j]] - out[cb[j]], vy = out[n + ca[j]] - out[n + cb[j]];
		double dist = std::sqrt(vx * vx + vy * vy);
		double over = (dist - init[t] * 1.25) / (dist * 2), under = (dist - init[t] * 0.75) / (dist * 2);
		double stress = dist / init[t];
		double ox = stress > 1.25 ? vx * over : 0.0, oy = stress > 1.25 ? vy * over : 0.0;
		double ux = stress < 0.75 ? vx * under : 0.0, uy = stress < 0.75 ? vy * under : 0.0;
		qx[t] = (ox + ux) * 0.8; qy[t] = (oy + uy) * 0.8;
	}
	for (int t = 0; t < m34; t++) { out[ca[m12 + t]] -= qx[t]; out[n + ca[m12 + t]] -= qy[t]; }
	for (int t = 0; t < m34; t++) { out[cb[m12 + t]] += qx[t]; out[n + cb[m12 + t]] += qy[t]; }
	double t1 = fp_now();
	fp_t[FP_FLOOR_SPRINGS] += t1 - t0;
	for (int i = 0; i < n; i++) sink += out[i] + leq[i % (m12 + 1)];

	// broad phase: the node pairs the walk visited
	unsigned long long overlaps = 0;
	for (size_t k = 0; k < fp_pairs.size(); k += 2) {
		const double* a = fp_pairs[k];
		const double* b = fp_pairs[k + 1];
		overlaps += !(a[0] > b[2] || a[2] < b[0] || a[1] > b[3] || a[3] < b[1]);
	}
	double t2 = fp_now();
	fp_t[FP_FLOOR_BROAD] += t2 - t1;
	// narrow phase: point-in-boxel tests
	unsigned long long inside = 0;
	for (size_t k = 0; k < fp_tests.size(); k += 5) {
		const int* v = &fp_tests[k];
		const Boxel* dummy = nullptr;
		(void)dummy;
		double px = P[2 * v[0]], py = P[2 * v[0] + 1];
		double tlx = P[2 * v[1]] - px, tly = P[2 * v[1] + 1] - py, trx = P[2 * v[2]] - px, tr_y = P[2 * v[2] + 1] - py;
		double blx = P[2 * v[3]] - px, bly = P[2 * v[3] + 1] - py, brx = P[2 * v[4]] - px, bry = P[2 * v[4] + 1] - py;
		double a = tlx * tr_y - tly * trx, b = trx * bry - tr_y * brx, c = brx * tly - bry * tlx;
		bool in = (c * a >= 0.0 && c * b >= 0.0);
		if (!in) {
			double d = tlx * bly - tly * blx, e = blx * bry - bly * brx;
			in = c * d >= 0.0 && c * e >= 0.0;
		}
		inside += in;
	}
	double t3 = fp_now();
	fp_t[FP_FLOOR_NARROW] += t3 - t2;
	// contacts: candidate distances, then the force arithmetic
	double fsum = 0.0;
	for (size_t k = 0; k < fp_contacts.size();) {
		const int p = fp_contacts[k], a = fp_contacts[k + 1], b = fp_contacts[k + 2], nc = fp_contacts[k + 3];
		double min_dist = 1e300;
		for (int c = 0; c < nc; c++) {
			int ea = fp_contacts[k + 4 + 2 * c], eb = fp_contacts[k + 5 + 2 * c];
			double bx = P[2 * eb] - P[2 * ea], by = P[2 * eb + 1] - P[2 * ea + 1];
			double len = std::sqrt(bx * bx + by * by);
			double sx = P[2 * p] - P[2 * ea], sy = P[2 * p + 1] - P[2 * ea + 1];
			double d = std::abs(bx * sy - sx * by) / len;
			min_dist = d < min_dist ? d : min_dist;
		}
		k += 4 + 2 * nc;
		double slx = P[2 * b] - P[2 * a], sly = P[2 * b + 1] - P[2 * a + 1];
		double nl = std::sqrt(sly * sly + slx * slx);
		double nx = -sly / nl, ny = slx / nl;
		double scale = collision_const_obj * (collision_base_dist_additive + min_dist);
		double nfx = nx * scale, nfy = ny * scale;
		double un = std::sqrt(nx * nx + ny * ny);
		double ux = nx / un, uy = ny / un;
		double v1 = -(ux * VT[2 * p] + uy * VT[2 * p + 1]) * collision_vel_damping;
		double v2 = (ux * VT[2 * a] + uy * VT[2 * a + 1]) * collision_vel_damping;
		double v3 = (ux * VT[2 * b] + uy * VT[2 * b + 1]) * collision_vel_damping;
		double tx = -uy, ty = ux;
		double proj = tx * VT[2 * p] + ty * VT[2 * p + 1];
		double nmag = std::sqrt(nfx * nfx + nfy * nfy);
		if (proj < 0) { proj = -proj; tx = -tx; ty = -ty; }
		double fr = friction_const * dynamic_friction_const * nmag * std::tanh(proj / (dynamic_friction_const * nmag));
		fsum += nfx + ux * v1 + tx * fr + v2 + v3 + nfy + ty * fr;
	}
	double t4 = fp_now();
	fp_t[FP_FLOOR_CONTACTS] += t4 - t3;
	// refit: min/max of every node of the moving objects
	std::vector<double> box(4 * (fp_refit.size() / 5 + 1));
	for (size_t k = 0, node = 0; k < fp_refit.size(); k += 5, node++) {
		const int* v = &fp_refit[k];
		double* bx = &box[4 * node];
		if (v[0] == -1) {
			bx[0] = std::min(std::min(P[2 * v[1]], P[2 * v[2]]), std::min(P[2 * v[3]], P[2 * v[4]]));
			bx[1] = std::min(std::min(P[2 * v[1] + 1], P[2 * v[2] + 1]), std::min(P[2 * v[3] + 1], P[2 * v[4] + 1]));
			bx[2] = std::max(std::max(P[2 * v[1]], P[2 * v[2]]), std::max(P[2 * v[3]], P[2 * v[4]]));
			bx[3] = std::max(std::max(P[2 * v[1] + 1], P[2 * v[2] + 1]), std::max(P[2 * v[3] + 1], P[2 * v[4] + 1]));
		} else {
			const double* l = &box[4 * v[1]];
			const double* r = &box[4 * v[2]];
			bx[0] = std::min(l[0], r[0]); bx[1] = std::min(l[1], r[1]);
			bx[2] = std::max(l[2], r[2]); bx[3] = std::max(l[3], r[3]);
		}
	}
	double t5 = fp_now();
	fp_t[FP_FLOOR_REFIT] += t5 - t4;
	fp_sink = sink + overlaps + inside + fsum + (box.empty() ? 0.0 : box[0]);
}
#endif

bool PhysicsEngine::fs_robot_self_colliding() {
	if (!fs_self_valid)
		return is_any_robot_self_colliding();
#ifdef FS_PROFILE
	if (fp_timed) fp_last = fp_now();
	struct Mark { ~Mark() { FP_MARK(FP_SELF); } } mark;
#endif
	for (int i = 0; i < objects->size(); i++) {
		if (!objects->at(i)->is_robot)
			continue;
		if (fs_self_count[i] * 1.0 > objects->at(i)->surface_boxels_index.size())
			return true;
	}
	return false;
}

bool PhysicsEngine::fs_substep(double dt) {
	fs_self_valid = false;
	if (!fs_layout_current())
		fs_build_layout();
	if (!fs_enabled)
		return false;
#ifdef FS_PROFILE
	fp_n[FC_SUBSTEPS]++;
	fp_record = fp_n[FC_SUBSTEPS] % 16 == 0;
	fp_timed = !fp_record;
	fp_n[FC_TIMED] += fp_timed;
	FP_COUNT(FC_POINTS, pos->cols());
	FP_COUNT(FC_EDGES, a_index->cols());
	FP_COUNT(FC_COMPACT, fs_points.size());
	FP_COUNT(FC_A12, fs_active12.size());
	FP_COUNT(FC_A34, fs_active34.size());
	FP_COUNT(FC_M12, fs_edges12.size());
	FP_COUNT(FC_M34, fs_sel34.size());
	fp_pairs.clear();
	fp_tests.clear();
	fp_contacts.clear();
	fp_refit.clear();
	if (fp_timed) fp_last = fp_now();
#endif
	fs_resolve_collisions();
	FP_MARK(FP_WALK);
	fs_self_valid = true;
	fs_update_actuators();
	FP_MARK(FP_ACT);
	fs_step_rk4(dt);
	FP_MARK(FP_RK4);
	fs_resolve_edge_constraints();
	FP_MARK(FP_CONS);
	update_true_vel(dt);
	FP_MARK(FP_TRUEVEL);
#ifdef FS_PROFILE
	if (fp_record) {
		fp_floor(dt);
		fp_n[FC_FLOOR_RUNS]++;
	}
	if (fp_timed) fp_last = fp_now();  // the self check after this substep is timed too
#endif
	return true;
}
