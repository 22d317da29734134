// Auto-Robotist patch to the EvoGym 2.0.0 simulator ("fast-static"): one physics substep computing
// exactly what PhysicsEngine's stock substep computes for every point that can move, bit for bit,
// while skipping work that cannot influence any moving point.
//
// A *static group* is the set of points created by one read_object_* call (one [min, max] point
// range, possibly several connected components) whose points are all fixed, that holds no robot
// and no rigid voxel (the rigid-edge pass is the only code that moves fixed points).  Springs never
// leave their group, collision forces are computed once per substep from committed positions, and
// the RK4 update of a fixed point is masked to zero, so a static group's springs, its intermediate
// RK4 states and its collisions with itself or with other static groups reach no moving point.
//
// Per substep this code therefore
//   * refits the bounding-volume trees of static groups only when their positions or velocities
//     changed bit-wise (revert, translate_object), compared with memcmp against a cached copy;
//   * traverses collisions between object pairs in stock order, skipping static-static pairs,
//     with allocation-free copies of the stock point/boxel routines (same arithmetic, same order)
//     and skipping a leaf paired with itself (every point is its own neighbour: no force);
//   * keeps the visual collision flags exactly as stock leaves them (the static-static flags are
//     recomputed whenever a static group changes; flags set last substep are cleared by list);
//   * runs update_actuators, the four RK4 stages and the edge constraints on a compact gather of
//     the points of non-static groups (fixed points of those groups included, so an anchored
//     bridge is integrated exactly as stock does), with each spring in its original order.
// Floating-point expressions are written in the same association as stock's Eigen expressions;
// with SSE2 (no FMA, no -ffast-math) packet and scalar arithmetic agree bit for bit, and tanh of a
// double is std::tanh on both paths.
#include "PhysicsEngine.h"

#include <cmath>
#include <cstring>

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

	if (N == 0 || O == 0 || (long)edges->size() != E || b_index->cols() != E)
		return;

	// groups: distinct [min, max] point ranges; they must tile the points without overlap
	fs_group_of_point.assign(N, -1);
	fs_groups.clear();
	fs_object_group.assign(O, -1);
	for (int o = 0; o < O; o++) {
		SimObject* obj = objects->at(o);
		int lo = obj->min_point_index, hi = obj->max_point_index;
		if (lo < 0 || hi >= N || lo > hi)
			return;
		int g = -1;
		for (int k = 0; k < (int)fs_groups.size(); k++)
			if (fs_groups[k].lo == lo && fs_groups[k].hi == hi) g = k;
		if (g == -1) {
			for (int p = lo; p <= hi; p++)
				if (fs_group_of_point[p] != -1)
					return;  // overlapping ranges: not the layout this code was written for
			g = fs_groups.size();
			FsGroup grp;
			grp.lo = lo;
			grp.hi = hi;
			grp.is_static = true;
			fs_groups.push_back(grp);
			for (int p = lo; p <= hi; p++)
				fs_group_of_point[p] = g;
		}
		fs_object_group[o] = g;
		fs_groups[g].objects.push_back(o);
	}
	for (int p = 0; p < N; p++)
		if (fs_group_of_point[p] == -1)
			return;

	for (int g = 0; g < (int)fs_groups.size(); g++) {
		FsGroup& grp = fs_groups[g];
		for (int p = grp.lo; p <= grp.hi; p++)
			if (!(*fixed)(0, p) || !(*fixed)(1, p))
				grp.is_static = false;
		for (int k = 0; k < (int)grp.objects.size(); k++) {
			SimObject* obj = objects->at(grp.objects[k]);
			if (obj->is_robot)
				grp.is_static = false;
			for (int j = 0; j < (int)obj->boxels.size(); j++)
				if (obj->boxels[j].cell_type == CELL_RIGID)
					grp.is_static = false;
		}
		grp.cache.clear();
	}
	fs_object_static.assign(O, 0);
	for (int o = 0; o < O; o++)
		fs_object_static[o] = fs_groups[fs_object_group[o]].is_static ? 1 : 0;

	// springs must stay inside their group
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (a < 0 || a >= N || b < 0 || b >= N || fs_group_of_point[a] != fs_group_of_point[b])
			return;
		if (edges->at(e).a_index != a || edges->at(e).b_index != b)
			return;
	}

	// compact numbering of the points of non-static groups (ascending global index)
	fs_compact_of_point.assign(N, -1);
	fs_points.clear();
	for (int p = 0; p < N; p++) {
		if (fs_groups[fs_group_of_point[p]].is_static)
			continue;
		fs_compact_of_point[p] = fs_points.size();
		fs_points.push_back(p);
	}
	fs_edges.clear();
	fs_ca.clear();
	fs_cb.clear();
	for (int e = 0; e < E; e++) {
		int a = (*a_index)[e], b = (*b_index)[e];
		if (fs_groups[fs_group_of_point[a]].is_static)
			continue;
		fs_edges.push_back(e);
		fs_ca.push_back(fs_compact_of_point[a]);
		fs_cb.push_back(fs_compact_of_point[b]);
	}
	const int n = fs_points.size();
	const int m = fs_edges.size();
	fs_mass_x.resize(n);
	fs_mass_y.resize(n);
	fs_mass_g.resize(n);
	fs_fixed_c.resize(n);
	for (int i = 0; i < n; i++) {
		int p = fs_points[i];
		fs_mass_x[i] = (*mass)(0, p);
		fs_mass_y[i] = (*mass)(1, p);
		fs_mass_g[i] = (*mass)(0, p);  // gravity uses row 0 of the mass matrix
		fs_fixed_c[i] = ((*fixed)(0, p) ? 1 : 0) | ((*fixed)(1, p) ? 2 : 0);
	}
	fs_spring_const.resize(m);
	fs_length_eq.resize(m);
	for (int j = 0; j < m; j++)
		fs_spring_const[j] = (*spring_const)[fs_edges[j]];
	for (int k = 0; k < 4; k++) {
		fs_state[k].resize(n);  // x, y, vx, vy at the start of the substep
		fs_stage[k].resize(n);
		for (int s = 0; s < 4; s++)
			fs_k[s][k].resize(n);
	}
	fs_fx.resize(n);
	fs_fy.resize(n);
	fs_qx.resize(m);
	fs_qy.resize(m);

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

void PhysicsEngine::fs_refresh_static_groups() {
	const int N = pos->cols();
	bool changed = false;
	for (int g = 0; g < (int)fs_groups.size(); g++) {
		FsGroup& grp = fs_groups[g];
		if (!grp.is_static)
			continue;
		const size_t count = 2 * (size_t)(grp.hi - grp.lo + 1);
		const double* p = pos->data() + 2 * (size_t)grp.lo;
		const double* v = vel->data() + 2 * (size_t)grp.lo;
		if (grp.cache.size() == 2 * count && std::memcmp(grp.cache.data(), p, count * sizeof(double)) == 0 &&
			std::memcmp(grp.cache.data() + count, v, count * sizeof(double)) == 0)
			continue;
		changed = true;
		grp.cache.resize(2 * count);
		std::memcpy(grp.cache.data(), p, count * sizeof(double));
		std::memcpy(grp.cache.data() + count, v, count * sizeof(double));
		for (int k = 0; k < (int)grp.objects.size(); k++)
			objects->at(grp.objects[k])->recompute_bbs(*pos);
	}
	if (!changed)
		return;

	// a static point holding -0.0 becomes +0.0 when stock adds its masked RK4 update (x + 0.0)
	fs_static_negative_zero = false;
	for (int g = 0; g < (int)fs_groups.size(); g++) {
		const FsGroup& grp = fs_groups[g];
		if (!grp.is_static)
			continue;
		for (size_t i = 0; i < grp.cache.size(); i++)
			if (grp.cache[i] == 0.0 && std::signbit(grp.cache[i]))
				fs_static_negative_zero = true;
	}

	// the flags that static-static pairs set (forces discarded: they act on fixed points only)
	Matrix<double, 2, Dynamic> saved_forces;
	saved_forces.swap(collision_forces);
	collision_forces = MatrixXd::Zero(2, N);
	std::vector<int> saved_points, saved_edges;
	saved_points.swap(fs_dirty_points);
	saved_edges.swap(fs_dirty_edges);
	const int O = objects->size();
	for (int i = 0; i < O; i++) {
		for (int j = i; j < O; j++) {
			if (!(fs_object_static[i] && fs_object_static[j]))
				continue;
			SimObject* a = objects->at(i);
			SimObject* b = objects->at(j);
			fs_resolve_object_collisions(a, &a->nodes[a->tree_root], b, &b->nodes[b->tree_root]);
		}
	}
	fs_static_flag_points.swap(fs_dirty_points);
	fs_static_flag_edges.swap(fs_dirty_edges);
	fs_dirty_points.swap(saved_points);
	fs_dirty_edges.swap(saved_edges);
	for (size_t k = 0; k < saved_points.size(); k++)
		fs_dirty_points.push_back(saved_points[k]);
	for (size_t k = 0; k < saved_edges.size(); k++)
		fs_dirty_edges.push_back(saved_edges[k]);
	collision_forces.swap(saved_forces);
}

void PhysicsEngine::fs_resolve_collisions() {
	const int N = pos->cols();
	const int O = objects->size();

	for (int i = 0; i < O; i++)
		if (!fs_object_static[i])
			objects->at(i)->recompute_bbs(*pos);

	// visualization only: surface boxels of static objects stay flagged (stock's self pass sets
	// every leaf against itself), the others are cleared and set by the traversal below
	for (int i = 0; i < O; i++) {
		SimObject* obj = objects->at(i);
		bool value = fs_object_static[i] != 0;
		for (int j = 0; j < obj->surface_boxels_index.size(); j++)
			obj->boxels[obj->surface_boxels_index[j]].is_colliding = value;
	}
	for (size_t k = 0; k < fs_dirty_points.size(); k++)
		point_is_colliding->at(fs_dirty_points[k]) = false;
	for (size_t k = 0; k < fs_dirty_edges.size(); k++)
		edges->at(fs_dirty_edges[k]).isColliding = false;
	fs_dirty_points.clear();
	fs_dirty_edges.clear();

	fs_refresh_static_groups();
	for (size_t k = 0; k < fs_static_flag_points.size(); k++) {
		point_is_colliding->at(fs_static_flag_points[k]) = true;
		fs_dirty_points.push_back(fs_static_flag_points[k]);
	}
	for (size_t k = 0; k < fs_static_flag_edges.size(); k++) {
		edges->at(fs_static_flag_edges[k]).isColliding = true;
		fs_dirty_edges.push_back(fs_static_flag_edges[k]);
	}

	if (collision_forces.cols() != N)
		collision_forces.resize(2, N);
	collision_forces.setZero();
	for (int i = 0; i < O; i++) {
		for (int j = i; j < O; j++) {
			if (fs_object_static[i] && fs_object_static[j])
				continue;
			SimObject* a = objects->at(i);
			SimObject* b = objects->at(j);
			fs_resolve_object_collisions(a, &a->nodes[a->tree_root], b, &b->nodes[b->tree_root]);
		}
	}
}

void PhysicsEngine::fs_resolve_object_collisions(SimObject* object_a, BBTreeNode* a_node, SimObject* object_b, BBTreeNode* b_node) {

	if (!a_node->bbox.in(&b_node->bbox))
		return;

	if (a_node->is_leaf && b_node->is_leaf) {
		object_a->boxels[a_node->boxel_index].is_colliding = true;
		object_b->boxels[b_node->boxel_index].is_colliding = true;
		// a boxel against itself: all its points are its own neighbours, nothing happens
		if (object_a == object_b && a_node->boxel_index == b_node->boxel_index)
			return;
		fs_resolve_boxel_collisions(&object_a->boxels[a_node->boxel_index], &object_b->boxels[b_node->boxel_index]);
		fs_resolve_boxel_collisions(&object_b->boxels[b_node->boxel_index], &object_a->boxels[a_node->boxel_index]);
		return;
	}

	if (a_node->is_leaf) {
		fs_resolve_object_collisions(object_a, a_node, object_b, &object_b->nodes[b_node->a_index]);
		fs_resolve_object_collisions(object_a, a_node, object_b, &object_b->nodes[b_node->b_index]);
		return;
	}

	if (b_node->is_leaf) {
		fs_resolve_object_collisions(object_a, &object_a->nodes[a_node->a_index], object_b, b_node);
		fs_resolve_object_collisions(object_a, &object_a->nodes[a_node->b_index], object_b, b_node);
		return;
	}

	if (a_node->bbox.area() < b_node->bbox.area()) {
		fs_resolve_object_collisions(object_a, a_node, object_b, &object_b->nodes[b_node->a_index]);
		fs_resolve_object_collisions(object_a, a_node, object_b, &object_b->nodes[b_node->b_index]);
	}
	else {
		fs_resolve_object_collisions(object_a, &object_a->nodes[a_node->a_index], object_b, b_node);
		fs_resolve_object_collisions(object_a, &object_a->nodes[a_node->b_index], object_b, b_node);
	}
}

void PhysicsEngine::fs_resolve_boxel_collisions(Boxel* main, Boxel* ref) {

	for (int i = 0; i < main->points.size(); i++) {

		bool is_neighbor = false;
		for (int j = 0; j < ref->points.size(); j++) {
			if (main->points[i] == ref->points[j])
				is_neighbor = true;
		}
		if (is_neighbor)
			continue;

		if (ref->point_in_boxel(pos->col(main->points[i]), *pos)) {
			int p = main->points[i];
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
	const int m = fs_edges.size();
	const double* P = pos->data();
	for (int j = 0; j < m; j++) {
		int e = fs_edges[j];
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

// slope of (x, y, vx, vy) at state s, times dt, into k (stock: get_pos_vel_slope(...) * dt)
void PhysicsEngine::fs_slope(std::vector<double>* s, std::vector<double>* k, double dt) {
	const int n = fs_points.size();
	const int m = fs_edges.size();
	const double* sx = s[0].data();
	const double* sy = s[1].data();
	const double* svx = s[2].data();
	const double* svy = s[3].data();
	double* fx = fs_fx.data();
	double* fy = fs_fy.data();
	double* qx = fs_qx.data();
	double* qy = fs_qy.data();
	const int* ca = fs_ca.data();
	const int* cb = fs_cb.data();
	const double* leq = fs_length_eq.data();
	const double* ks = fs_spring_const.data();

	for (int i = 0; i < n; i++) {
		fx[i] = 0.0;
		fy[i] = 0.0;
	}
	for (int j = 0; j < m; j++) {
		double vx = sx[ca[j]] - sx[cb[j]];
		double vy = sy[ca[j]] - sy[cb[j]];
		double dist = std::sqrt(vx * vx + vy * vy);
		double mag = (dist - leq[j]) * ks[j] / dist;
		qx[j] = vx * mag;
		qy[j] = vy * mag;
	}
	for (int j = 0; j < m; j++) {
		fx[ca[j]] -= qx[j];
		fy[ca[j]] -= qy[j];
	}
	for (int j = 0; j < m; j++) {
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
	double* kx = k[0].data();
	double* ky = k[1].data();
	double* kvx = k[2].data();
	double* kvy = k[3].data();
	for (int i = 0; i < n; i++) {
		double px = fx[i] + svx[i] * drag;
		double py = fy[i] + svy[i] * drag;
		py += mg[i] * grav;
		px += cf[2 * gp[i]];
		py += cf[2 * gp[i] + 1];
		bool colliding = sy[i] < 0;
		double normal_force = (colliding ? sy[i] : 0.0) * ground;
		py += normal_force;
		double friction = colliding ? std::tanh(svx[i] * normal_force * dynamic_friction_const) : 0.0;
		px += friction_scale * (normal_force * friction);
		kx[i] = svx[i] * dt;
		ky[i] = svy[i] * dt;
		kvx[i] = (px / mx[i]) * dt;
		kvy[i] = (py / my[i]) * dt;
	}
}

void PhysicsEngine::fs_step_rk4(double dt) {
	const int n = fs_points.size();
	double* P = pos->data();
	double* V = vel->data();
	const int* gp = fs_points.data();
	for (int i = 0; i < n; i++) {
		int p = gp[i];
		fs_state[0][i] = P[2 * p];
		fs_state[1][i] = P[2 * p + 1];
		fs_state[2][i] = V[2 * p];
		fs_state[3][i] = V[2 * p + 1];
	}

	fs_slope(fs_state, fs_k[0], dt);
	for (int c = 0; c < 4; c++)
		for (int i = 0; i < n; i++)
			fs_stage[c][i] = fs_state[c][i] + fs_k[0][c][i] * 0.5;
	fs_slope(fs_stage, fs_k[1], dt);
	for (int c = 0; c < 4; c++)
		for (int i = 0; i < n; i++)
			fs_stage[c][i] = fs_state[c][i] + fs_k[1][c][i] * 0.5;
	fs_slope(fs_stage, fs_k[2], dt);
	for (int c = 0; c < 4; c++)
		for (int i = 0; i < n; i++)
			fs_stage[c][i] = fs_state[c][i] + fs_k[2][c][i];
	fs_slope(fs_stage, fs_k[3], dt);

	for (int c = 0; c < 4; c++) {
		const double* k1 = fs_k[0][c].data();
		const double* k2 = fs_k[1][c].data();
		const double* k3 = fs_k[2][c].data();
		const double* k4 = fs_k[3][c].data();
		double* out = c < 2 ? P : V;
		const int row = c & 1;
		const int mask = row == 0 ? 1 : 2;
		for (int i = 0; i < n; i++) {
			double update = (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) / 6;
			if (fs_fixed_c[i] & mask)
				update = 0.0;
			out[2 * gp[i] + row] += update;
		}
	}

	if (fs_static_negative_zero) {
		for (int g = 0; g < (int)fs_groups.size(); g++) {
			if (!fs_groups[g].is_static)
				continue;
			for (int p = fs_groups[g].lo; p <= fs_groups[g].hi; p++) {
				P[2 * p] += 0.0;
				P[2 * p + 1] += 0.0;
				V[2 * p] += 0.0;
				V[2 * p + 1] += 0.0;
			}
		}
		fs_static_negative_zero = false;
	}
}

void PhysicsEngine::fs_resolve_edge_constraints() {

	double thresh_diff = 0.25;
	double thresh_diff_rigid = 0.03;

	const int m = fs_edges.size();
	double* P = pos->data();
	double* cx = fs_qx.data();
	double* cy = fs_qy.data();
	for (int j = 0; j < m; j++) {
		int e = fs_edges[j];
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
		cx[j] = (ox + ux) * 0.8;
		cy[j] = (oy + uy) * 0.8;
	}
	for (int j = 0; j < m; j++) {
		int a = (*a_index)[fs_edges[j]];
		P[2 * a] -= (*fixed)(0, a) ? 0.0 : cx[j];
		P[2 * a + 1] -= (*fixed)(1, a) ? 0.0 : cy[j];
	}
	for (int j = 0; j < m; j++) {
		int b = (*b_index)[fs_edges[j]];
		P[2 * b] += (*fixed)(0, b) ? 0.0 : cx[j];
		P[2 * b + 1] += (*fixed)(1, b) ? 0.0 : cy[j];
	}

	for (int i = 0; i < objects->size(); i++) {
		if (fs_object_static[i])
			continue;  // no rigid voxel in a static group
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

bool PhysicsEngine::fs_substep(double dt) {
	if (!fs_layout_current())
		fs_build_layout();
	if (!fs_enabled)
		return false;
	fs_resolve_collisions();
	fs_update_actuators();
	fs_step_rk4(dt);
	fs_resolve_edge_constraints();
	update_true_vel(dt);
	return true;
}
