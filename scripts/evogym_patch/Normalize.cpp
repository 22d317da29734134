// Auto-Robotist patch to the EvoGym 2.0.0 simulator extension ("normalize"): the PPO training loop's
// observation and reward normalisation (autorobotist.evaluation.protocols.ppo.Normalizer, sb3's
// VecNormalize) in one call per step each, reproducing its numpy expressions bit for bit.  Not
// simulation: it rides in this extension because it is the project's one C++ build.  Not part of the
// simulator build id, only of the wheel's (the patch id).
//
// The numpy expressions it reproduces (every array float64; n rows, a Python int):
//   running statistics (RunningMeanStd.update of a batch x (n, *shape)):
//     b_mean = np.add.reduce(x, 0) / n      numpy sums the n rows one after the other from +0.0
//                                           (for n < 8; the Python side checks the shape first)
//     b_var  = np.add.reduce(np.square(x - b_mean), 0) / n
//     delta  = b_mean - mean;  tot = count + n
//     mean   = mean + delta * n / tot
//     var    = (var * count + b_var * n + np.square(delta) * count * n / tot) / tot
//     count  = n + count
//   observations: clip((obs - mean) / sqrt(var + eps), -c, c), then the float32 cast of the rollout
//     storage's assignment (round to nearest)
//   rewards: ret = ret * gamma + r; the statistics of ret (shape ()); clip(r / sqrt(var + eps), -c, c)
//     cast to float32; ret[done] = 0.0
// np.clip's rule for float64 (numpy's _NPY_MIN(_NPY_MAX(x, lo), hi), NaN kept).  Each product and sum
// is a separate IEEE double operation: this file is compiled with -ffp-contract=off (the patch adds it
// to the CMake source properties), so no multiply-add is fused.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <cmath>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

using F64 = py::array_t<double, py::array::c_style>;
using F32 = py::array_t<float, py::array::c_style>;
using Bool = py::array_t<bool, py::array::c_style>;

double np_clip(double x, double lo, double hi) {
	double v = std::isnan(x) ? x : (x > lo ? x : lo);
	return std::isnan(v) ? v : (v < hi ? v : hi);
}

void need(bool ok, const std::string& msg) {
	if (!ok) throw py::value_error(msg);
}

// RunningMeanStd.update: rows x[i * d + j], i < n, into mean/var (d,) in place; returns the new count
double update_stats(const double* x, long n, long d, double* mean, double* var, double count,
					std::vector<double>& b_mean, std::vector<double>& b_var) {
	b_mean.assign(d, 0.0);
	b_var.assign(d, 0.0);
	for (long i = 0; i < n; i++)
		for (long j = 0; j < d; j++) b_mean[j] = b_mean[j] + x[i * d + j];
	const double nd = (double)n;
	for (long j = 0; j < d; j++) b_mean[j] = b_mean[j] / nd;
	for (long i = 0; i < n; i++)
		for (long j = 0; j < d; j++) {
			const double dev = x[i * d + j] - b_mean[j];
			b_var[j] = b_var[j] + dev * dev;
		}
	const double tot = count + nd;
	for (long j = 0; j < d; j++) {
		const double bv = b_var[j] / nd;
		const double delta = b_mean[j] - mean[j];
		mean[j] = mean[j] + delta * nd / tot;
		const double m2 = var[j] * count + bv * nd + delta * delta * count * nd / tot;
		var[j] = m2 / tot;
	}
	return nd + count;
}

// the observation normaliser of one step: obs (n, d) → out (n, d) float32, the statistics first if update
class ObsNormalizer {
public:
	double step(F64 obs, F64 mean, F64 var, double count, bool update, double eps, double clip, F32 out) {
		need(obs.ndim() == 2, "obs must be (n_envs, obs_dim)");
		const long n = (long)obs.shape(0), d = (long)obs.shape(1);
		need(mean.ndim() == 1 && mean.shape(0) == d && var.ndim() == 1 && var.shape(0) == d,
			 "mean and var must be (obs_dim,)");
		need(out.ndim() == 2 && out.shape(0) == n && out.shape(1) == d, "out must be (n_envs, obs_dim)");
		const double* x = obs.data();
		double* m = mean.mutable_data();
		double* v = var.mutable_data();
		if (update) count = update_stats(x, n, d, m, v, count, b_mean_, b_var_);
		float* o = out.mutable_data();
		for (long j = 0; j < d; j++) {
			const double s = std::sqrt(v[j] + eps);
			for (long i = 0; i < n; i++) o[i * d + j] = (float)np_clip((x[i * d + j] - m[j]) / s, -clip, clip);
		}
		return count;
	}

private:
	std::vector<double> b_mean_, b_var_;
};

// the reward normaliser of one step: rewards (n,), ends (n,) → out (n,) float32; ret (n,) and the
// return's statistics (0-d mean and var) in place; returns the new count
double reward_step(F64 rewards, Bool done, F64 ret, F64 mean, F64 var, double count, double gamma, double eps,
				   double clip, F32 out) {
	need(rewards.ndim() == 1, "rewards must be (n_envs,)");
	const long n = (long)rewards.shape(0);
	need(done.ndim() == 1 && done.shape(0) == n && ret.ndim() == 1 && ret.shape(0) == n,
		 "done and ret must be (n_envs,)");
	need(mean.ndim() == 0 && var.ndim() == 0, "the return's mean and var must be 0-d arrays");
	need(out.ndim() == 1 && out.shape(0) == n, "out must be (n_envs,)");
	const double* r = rewards.data();
	double* rt = ret.mutable_data();
	for (long i = 0; i < n; i++) rt[i] = rt[i] * gamma + r[i];
	std::vector<double> b_mean, b_var;
	count = update_stats(rt, n, 1, mean.mutable_data(), var.mutable_data(), count, b_mean, b_var);
	const double s = std::sqrt(*var.data() + eps);
	float* o = out.mutable_data();
	const bool* dn = done.data();
	for (long i = 0; i < n; i++) {
		o[i] = (float)np_clip(r[i] / s, -clip, clip);
		if (dn[i]) rt[i] = 0.0;
	}
	return count;
}

}  // namespace

void autorobotist_bind_normalize(py::module_& m) {
	py::class_<ObsNormalizer>(m, "ObsNormalizer")
		.def(py::init<>())
		.def("step", &ObsNormalizer::step, py::arg("obs").noconvert(), py::arg("mean").noconvert(),
			 py::arg("var").noconvert(), py::arg("count"), py::arg("update"), py::arg("eps"), py::arg("clip"),
			 py::arg("out").noconvert());
	m.def("reward_normalize", &reward_step, py::arg("rewards").noconvert(), py::arg("done").noconvert(),
		  py::arg("ret").noconvert(), py::arg("mean").noconvert(), py::arg("var").noconvert(), py::arg("count"),
		  py::arg("gamma"), py::arg("eps"), py::arg("clip"), py::arg("out").noconvert());
	m.attr("AUTOROBOTIST_NORMALIZE") = 1;
}
