// A C interface to libviso2's VisualOdometryStereo for benchmarks/bench_viso2.py (ctypes).
//
// libviso2 itself (Andreas Geiger, GPL) is not part of this repository: build this file against its
// sources with benchmarks/build_viso2.sh (docs/baselines.md says how). Parameters are libviso2's
// defaults (VisualOdometryStereo::parameters()) except the calibration, which the caller gives.
//
// Pose convention, as libviso2's demo.cpp: getMotion() is the camera motion Tr_delta with
// p_t = Tr_delta * p_{t-1}; the pose of camera 0 (T_c0_ci) is accumulated as pose = pose * inv(Tr_delta).
// The first frame (no previous pair) and every frame whose process() fails keep the last pose
// (the demo's behaviour), or, with extrapolate != 0, apply the last successful motion again
// (getMotion() still returns it after a failure).
#include <stdint.h>

#include "viso_stereo.h"

namespace {

struct Viso2 {
  VisualOdometryStereo vo;
  Matrix pose;
  bool has_motion;
  explicit Viso2(const VisualOdometryStereo::parameters &p)
      : vo(p), pose(Matrix::eye(4)), has_motion(false) {}
};

// Row-major through Matrix::getData (FLOAT is double), which every copy of libviso2 has, rather than
// the member `val` that some vendored copies rename. getData is not const, hence the copy.
void copy_out(Matrix M, double *out) { M.getData(out); }

}  // namespace

extern "C" {

// A new estimator for a rectified rig: focal length and principal point (pixels), baseline (metres).
void *viso2_create(double f, double cu, double cv, double base) {
  VisualOdometryStereo::parameters param;
  param.calib.f = f;
  param.calib.cu = cu;
  param.calib.cv = cv;
  param.base = base;
  return new Viso2(param);
}

void viso2_destroy(void *handle) { delete static_cast<Viso2 *>(handle); }

// Process one rectified 8-bit stereo pair (row stride = width). Returns 1 when libviso2 estimated
// the motion, 0 when it did not (first frame, too few matches); pose_out receives the 4x4 row-major
// pose T_c0_ci after this frame, motion_out (may be null) libviso2's Tr_delta.
int viso2_process(void *handle, uint8_t *left, uint8_t *right, int32_t width, int32_t height,
                  int32_t extrapolate, double *pose_out, double *motion_out) {
  Viso2 *v = static_cast<Viso2 *>(handle);
  int32_t dims[3] = {width, height, width};
  bool ok = v->vo.process(left, right, dims);
  if (ok || (extrapolate && v->has_motion)) {
    v->pose = v->pose * Matrix::inv(v->vo.getMotion());
    v->has_motion = v->has_motion || ok;
  }
  copy_out(v->pose, pose_out);
  if (motion_out) copy_out(v->vo.getMotion(), motion_out);
  return ok ? 1 : 0;
}

// Matches and inliers of the last process() call (after bucketing).
int viso2_matches(void *handle) { return static_cast<Viso2 *>(handle)->vo.getNumberOfMatches(); }
int viso2_inliers(void *handle) { return static_cast<Viso2 *>(handle)->vo.getNumberOfInliers(); }
}
