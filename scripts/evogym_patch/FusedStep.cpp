// Auto-Robotist patch to the EvoGym 2.0.0 simulator ("fused step"): one task env step in one call --
// the action's offset and clip, the simulator's own set_action and step, and the observation and
// centres that autorobotist.tasks.fused builds from the state afterwards -- reproducing that module's
// numpy expressions bit for bit.  No physics here: Sim::set_action and Sim::step are called as they
// are, so this file is not part of the simulator build id (FAST_STATIC physics), only of the wheel's.
//
// The numpy expressions it reproduces, on the binding's (2, n) column-major arrays:
//   raw      = C++ array / EvoSim.VOXEL_SIZE                    (EvoSim.object_pos_at_time)
//   mean     = np.add.reduce(x, 1) / n: numpy walks a column-major (2, n) array column by column,
//              so each row is summed left to right from +0.0 (0.0 + -0.0 is +0.0, as numpy gives)
//   vel_com  = mean(raw_vel) * VOXEL                            (2,)
//   ort      = Sim::object_orientation_at_time                  (1,)
//   rel_pos  = (raw_pos - mean(raw_pos)) * VOXEL, row 0 then row 1    (2n,)
//   package  = mean(raw_vel * VOXEL), package centre - robot centre, mean(raw_pkg_vel * VOXEL)   (6,)
//   floor    = BenchmarkBase.get_floor_obs of the "ground" object, sight voxels each side: the highest
//              ground point below the robot's raw centre in each 1-voxel column, as a distance
//              clipped to [0, 5] (np.clip's scalar rule: NaN kept, max then min), times VOXEL  (2s+1,)
//   centres  = mean(raw_pos * VOXEL), mean(raw_pkg_pos * VOXEL) (the reward's inputs)
//   reward centre (with a reward shift s, (2,)) = mean(raw_pos * VOXEL - s): the centre of the
//              positions a reward reads that shifts them first (the 10x10 Balancer's height target)
// Each product and sum is a separate IEEE double operation: this file is compiled with
// -ffp-contract=off (the patch adds it to the CMake source properties), so no multiply-add is fused.
#include "Sim.h"

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

namespace py = pybind11;

// a float64 input array, converted (copied) when it is not one already
using In = py::array_t<double, py::array::c_style | py::array::forcecast>;

namespace {

enum Piece { VEL_COM = 1, ORT = 2, REL_POS = 3, PACKAGE = 4, FLOOR = 5 };

// np.clip(x, lo, hi) for one float64: numpy's _NPY_MIN(_NPY_MAX(x, lo), hi)
double np_clip(double x, double lo, double hi) {
	double v = std::isnan(x) ? x : (x > lo ? x : lo);
	return std::isnan(v) ? v : (v < hi ? v : hi);
}

// numpy's mean of row r of a (2, n) column-major array, each element first mapped by f
template <class F>
double row_mean(const Matrix<double, 2, Dynamic>& x, int r, F f) {
	double s = 0.0;
	for (Eigen::Index j = 0; j < x.cols(); j++) s += f(x(r, j));
	return s / (double)x.cols();
}

class FusedStepper {
public:
	// indices: the robot's actuator indices in EvoSim's order (what EvoSim.set_action stacks beside the action)
	// sight: voxels each side of the floor piece (FLOOR in plan)
	// reward_shift: empty, or the (x, y) the reward subtracts from every robot position (state()[4:6])
	FusedStepper(Sim& sim, std::vector<int> plan, In indices, In low, In high, double offset,
				 double scale, double voxel, int sight, std::vector<double> reward_shift)
		: sim_(sim), plan_(std::move(plan)), offset_(offset), scale_(scale), voxel_(voxel), sight_(sight),
		  shift_(std::move(reward_shift)) {
		n_act_ = (int)indices.size();
		if (low.size() != n_act_ || high.size() != n_act_)
			throw py::value_error("FusedStepper: action bounds do not match the robot's actuators");
		if (!shift_.empty() && shift_.size() != 2)
			throw py::value_error("FusedStepper: the reward shift has 2 values (x, y), got " +
								  std::to_string(shift_.size()));
		action_.resize(n_act_, 2);
		for (int i = 0; i < n_act_; i++) action_(i, 0) = indices.data()[i];
		low_.assign(low.data(), low.data() + n_act_);
		high_.assign(high.data(), high.data() + n_act_);
		long n_points = sim_.object_pos_at_time(sim_.get_time(), "robot").cols();
		for (int p : plan_) {
			if (p == VEL_COM) obs_dim_ += 2;
			else if (p == ORT) obs_dim_ += 1;
			else if (p == REL_POS) obs_dim_ += 2 * n_points;
			else if (p == PACKAGE) { obs_dim_ += 6; package_ = true; }
			else if (p == FLOOR) {
				if (sight_ < 0) throw py::value_error("FusedStepper: the floor piece needs sight >= 0");
				obs_dim_ += 2 * sight_ + 1;
			}
			else throw py::value_error("FusedStepper: unknown observation piece " + std::to_string(p));
		}
		seen_.assign(2 * std::max(sight_, 0) + 1, 0);
		obs_ = py::array_t<double>(obs_dim_);
		state_ = py::array_t<double>(6);
		std::fill(state_.mutable_data(), state_.mutable_data() + 6, 0.0);
	}

	// the state now: robot centre, (package tasks) package centre and (with a reward shift) the reward
	// centre into state()
	void read_state() {
		long t = sim_.get_time();
		Matrix<double, 2, Dynamic> pos = sim_.object_pos_at_time(t, "robot");
		write_centres(pos, t);
	}

	// one step for the policy action (n_actuators,): the simulator's "unstable" flag; obs() and state()
	// then hold the new observation and centres
	bool step(In action) {
		if (action.size() != n_act_)
			throw py::value_error("expected action with " + std::to_string(n_act_) + " values but got " +
								  std::to_string(action.size()) + " for robot");
		const double* a = action.data();
		for (int i = 0; i < n_act_; i++) {  // np.clip(a + offset, low, high), NaN kept
			double v = a[i] + offset_;
			if (v < low_[i]) v = low_[i];
			if (high_[i] < v) v = high_[i];
			action_(i, 1) = v;
		}
		sim_.set_action("robot", action_);
		bool done = sim_.step();
		long t = sim_.get_time();
		const double sc = scale_, vx = voxel_;
		auto raw = [sc](double v) { return v / sc; };
		auto raw_scaled = [sc, vx](double v) { return v / sc * vx; };
		Matrix<double, 2, Dynamic> pos = sim_.object_pos_at_time(t, "robot");
		Matrix<double, 2, Dynamic> vel, pkg_vel;
		write_centres(pos, t);
		const double* st = state_.data();
		bool have_raw_centre = false;
		double m0 = 0.0, m1 = 0.0;  // the robot's raw centre (rel_pos and floor both read it)
		double* o = obs_.mutable_data();
		for (int p : plan_) {
			if (p == VEL_COM || p == PACKAGE) {
				if (vel.cols() == 0) vel = sim_.object_vel_at_time(t, "robot");
			}
			if (p == VEL_COM) {
				*o++ = row_mean(vel, 0, raw) * vx;
				*o++ = row_mean(vel, 1, raw) * vx;
			} else if (p == ORT) {
				*o++ = sim_.object_orientation_at_time(t, "robot");
			} else if (p == REL_POS || p == FLOOR) {
				if (!have_raw_centre) {
					m0 = row_mean(pos, 0, raw);
					m1 = row_mean(pos, 1, raw);
					have_raw_centre = true;
				}
				if (p == REL_POS) {
					const Eigen::Index n = pos.cols();
					for (Eigen::Index j = 0; j < n; j++) *o++ = (pos(0, j) / sc - m0) * vx;
					for (Eigen::Index j = 0; j < n; j++) *o++ = (pos(1, j) / sc - m1) * vx;
				} else {
					write_floor(m0, m1, sim_.object_pos_at_time(t, "ground"), o);
					o += 2 * sight_ + 1;
				}
			} else {  // PACKAGE
				pkg_vel = sim_.object_vel_at_time(t, "package");
				*o++ = row_mean(vel, 0, raw_scaled);
				*o++ = row_mean(vel, 1, raw_scaled);
				*o++ = st[2] - st[0];
				*o++ = st[3] - st[1];
				*o++ = row_mean(pkg_vel, 0, raw_scaled);
				*o++ = row_mean(pkg_vel, 1, raw_scaled);
			}
		}
		return done;
	}

	// BenchmarkBase.get_floor_obs(robot, ["ground"], sight) from the robot's raw centre (cx, cy) and the
	// ground's C++ array
	void write_floor(double cx, double cy, const Matrix<double, 2, Dynamic>& ground, double* o) {
		const double sc = scale_;
		const double sight_range = 5.0;
		const double reach = sight_ + 0.5;
		for (int i = 0; i < 2 * sight_ + 1; i++) o[i] = (0.0 - sight_range) + cy;  // np.zeros(..) - 5 + cy
		for (Eigen::Index j = 0; j < ground.cols(); j++) {
			const double gx = ground(0, j) / sc, gy = ground(1, j) / sc;
			if (!(gx > cx - reach) || !(gx < cx + reach) || !(gy < cy)) continue;
			for (int i = -sight_; i <= sight_; i++) {
				if (gx > cx + (i - 0.5) && gx < cx + (i + 0.5)) {
					double& e = o[i + sight_];
					if (!seen_[i + sight_] || gy > e) e = gy;  // np.max of the column's points
					seen_[i + sight_] = 1;
				}
			}
		}
		for (int i = 0; i < 2 * sight_ + 1; i++) {
			o[i] = np_clip(cy - o[i], 0.0, sight_range) * voxel_;
			seen_[i] = 0;
		}
	}

	// state()'s centres from the robot's C++ positions (and, for package tasks, the package's at time t)
	void write_centres(const Matrix<double, 2, Dynamic>& pos, long t) {
		const double sc = scale_, vx = voxel_;
		auto raw_scaled = [sc, vx](double v) { return v / sc * vx; };
		double* st = state_.mutable_data();
		st[0] = row_mean(pos, 0, raw_scaled);
		st[1] = row_mean(pos, 1, raw_scaled);
		if (package_) {
			Matrix<double, 2, Dynamic> pkg = sim_.object_pos_at_time(t, "package");
			st[2] = row_mean(pkg, 0, raw_scaled);
			st[3] = row_mean(pkg, 1, raw_scaled);
		}
		if (!shift_.empty()) {  // numpy: mean(pos * VOXEL - shift[:, None], 1)
			const double s0 = shift_[0], s1 = shift_[1];
			st[4] = row_mean(pos, 0, [sc, vx, s0](double v) { return v / sc * vx - s0; });
			st[5] = row_mean(pos, 1, [sc, vx, s1](double v) { return v / sc * vx - s1; });
		}
	}

	py::array_t<double> obs() const { return obs_; }
	py::array_t<double> state() const { return state_; }

private:
	Sim& sim_;
	std::vector<int> plan_;
	double offset_, scale_, voxel_;
	int sight_ = 0;
	std::vector<double> shift_;  // the reward's shift of the robot's positions (x, y), or empty
	int n_act_ = 0;
	std::vector<char> seen_;  // per floor column: a ground point was found (write_floor)
	long obs_dim_ = 0;
	bool package_ = false;
	MatrixXd action_;
	std::vector<double> low_, high_;
	py::array_t<double> obs_, state_;
};

}  // namespace

void autorobotist_bind_fused_step(py::module_& m) {
	py::class_<FusedStepper>(m, "FusedStepper")
		.def(py::init<Sim&, std::vector<int>, In, In, In, double, double, double, int, std::vector<double>>(),
			 py::keep_alive<1, 2>(), py::arg("sim"), py::arg("plan"), py::arg("indices"), py::arg("low"), py::arg("high"),
			 py::arg("offset"), py::arg("scale"), py::arg("voxel"), py::arg("sight") = 0,
			 py::arg("reward_shift") = std::vector<double>())
		.def("read_state", &FusedStepper::read_state)
		.def("step", &FusedStepper::step, py::arg("action"))
		.def("obs", &FusedStepper::obs)
		.def("state", &FusedStepper::state);
	m.attr("AUTOROBOTIST_FUSED_STEP") = 2;  // 2: the reward shift (state()[4:6])
}
