/*
 * LD_PRELOAD guard for ORB-SLAM3 1.0's abort in Sim3Solver::ComputeSim3 (UZ-SLAMLab/ORB_SLAM3
 * #608, #519).
 *
 * Loop/merge detection (LoopClosing::DetectCommonRegionsFromBoW -> Sim3Solver::iterate) solves
 * Horn's closed-form Sim3 for RANSAC samples of three matches.  When the three matches of the
 * current keyframe name one and the same map point (the sample's first point set has no spread:
 * measured on urban_rain_100, 2026-12-21), the quaternion's vector part is zero, the rotation
 * 0/0 = NaN, and Sophus::SO3f::exp aborts the whole process ("SO3::exp failed! omega: -nan").
 * Such a sample defines no Sim3 at all.  The wheel we use cannot be rebuilt here, so this shim
 * makes ORB-SLAM3 skip that sample, and changes nothing else:
 *
 *  - it interposes ComputeSim3 (Sim3Solver::iterate calls it through the PLT) and marks the
 *    thread as "inside ComputeSim3" with a jump buffer, then calls the original;
 *  - it interposes abort(): inside ComputeSim3 it jumps back instead of ending the process
 *    (the Sophus message is already printed; nothing between it and abort() owns memory);
 *  - the original is then called once more with an *unscorable* sample: a valid Sim3 (a half
 *    turn, scale 1) whose translation puts every point of either keyframe 10 km to the side of
 *    the other camera, so CheckInliers counts no inlier and RANSAC draws its next sample, as it
 *    does after any sample with few inliers.  A second abort is a real abort.
 *
 * A run that never reaches the abort executes exactly the original code.  Each rescue writes
 * one line (RESCUE_LINE) to stderr, the ORB-SLAM3 log, which the runner counts; any other abort
 * prints its call stack there before it ends the process.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <execinfo.h>
#include <link.h>
#include <math.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define COMPUTE_SIM3 "_ZN9ORB_SLAM310Sim3Solver11ComputeSim3ERN5Eigen6MatrixIfLi3ELi3ELi0ELi3ELi3EEES4_"
#define RESCUE_LINE "[sim3_guard] ComputeSim3 abort averted"
#define ASIDE_M 1e4f

/* Eigen::Matrix3f: 9 floats, column-major; each column is one point (camera frame, metres). */
typedef void (*compute_sim3_fn)(void *self, float *p1, float *p2);
typedef void (*abort_fn)(void) __attribute__((noreturn));

static __thread sigjmp_buf *inside_compute_sim3;

/* backtrace() loads libgcc_s (and allocates) on first use: do that now, so a later abort from
 * inside malloc (heap corruption) cannot deadlock on the allocator's lock in our handler. */
__attribute__((constructor)) static void load_unwinder(void) {
    void *frame[1];
    backtrace(frame, 1);
}

void abort(void) {
    sigjmp_buf *back = inside_compute_sim3;
    if (back) {
        inside_compute_sim3 = NULL;
        siglongjmp(*back, 1);
    }
    /* Any other abort stays one, with the calls that led to it in the log. */
    void *calls[48];
    const int depth = backtrace(calls, 48);
    fputs("[sim3_guard] abort outside ComputeSim3, called from:\n", stderr);
    backtrace_symbols_fd(calls, depth, 2);
    abort_fn real_abort = (abort_fn)dlsym(RTLD_NEXT, "abort");
    if (real_abort)
        real_abort();
    _exit(134);
}

static void centroid(const float *p, float c[3]) {
    for (int row = 0; row < 3; ++row)
        c[row] = (p[row] + p[3 + row] + p[6 + row]) / 3.f;
}

/* Largest distance of a point of p from the centroid c. */
static float spread(const float *p, const float c[3]) {
    float widest = 0.f;
    for (int col = 0; col < 3; ++col) {
        const float *x = p + 3 * col;
        const float d = sqrtf((x[0] - c[0]) * (x[0] - c[0]) + (x[1] - c[1]) * (x[1] - c[1]) +
                              (x[2] - c[2]) * (x[2] - c[2]));
        widest = d > widest ? d : widest;
    }
    return widest;
}

/* q1_k = c1 + ASIDE_M e_x + e_k and q2_k = c2 + R^T e_k with R = diag(-1, 1, -1): Horn's
 * solution is R, s = 1, t = c1 + ASIDE_M e_x - R c2, which maps any point near c2 ASIDE_M to
 * the side of camera 1 (and back: R^T e_x = -e_x), i.e. ~fx * 400 px outside either image. */
static void unscorable_sample(const float *p1, const float *p2, float *q1, float *q2) {
    float c1[3], c2[3];
    centroid(p1, c1);
    centroid(p2, c2);
    static const float turn[3] = {-1.f, 1.f, -1.f};
    for (int col = 0; col < 3; ++col)
        for (int row = 0; row < 3; ++row) {
            const float unit = row == col ? 1.f : 0.f;
            q1[3 * col + row] = c1[row] + (row == 0 ? ASIDE_M : 0.f) + unit;
            q2[3 * col + row] = c2[row] + turn[row] * unit;
        }
}

void _ZN9ORB_SLAM310Sim3Solver11ComputeSim3ERN5Eigen6MatrixIfLi3ELi3ELi0ELi3ELi3EEES4_(
        void *self, float *p1, float *p2);

/* ORB-SLAM3's library is dlopen'ed by Python with local scope, where RTLD_NEXT does not look:
 * ask each loaded object but this one for its own ComputeSim3. */
struct search {
    void *self_base;
    void *interposer;
    compute_sim3_fn found;
};

static int find_original(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    struct search *s = data;
    if ((void *)info->dlpi_addr == s->self_base || !info->dlpi_name || !info->dlpi_name[0])
        return 0;
    void *object = dlopen(info->dlpi_name, RTLD_LAZY | RTLD_NOLOAD);
    if (!object)
        return 0;
    compute_sim3_fn candidate = (compute_sim3_fn)dlsym(object, COMPUTE_SIM3);
    dlclose(object);
    if (!candidate || (void *)candidate == s->interposer)
        return 0;  /* not defined there, or found through this shim */
    s->found = candidate;
    return 1;
}

static compute_sim3_fn original_compute_sim3(void) {
    static compute_sim3_fn original;
    if (original)
        return original;
    Dl_info self;
    struct search s = {NULL, (void *)_ZN9ORB_SLAM310Sim3Solver11ComputeSim3ERN5Eigen6MatrixIfLi3ELi3ELi0ELi3ELi3EEES4_, NULL};
    if (dladdr((void *)original_compute_sim3, &self))
        s.self_base = self.dli_fbase;
    dl_iterate_phdr(find_original, &s);
    if (!s.found) {
        fputs("[sim3_guard] no loaded library defines " COMPUTE_SIM3 "\n", stderr);
        _exit(127);
    }
    original = s.found;
    return original;
}

void _ZN9ORB_SLAM310Sim3Solver11ComputeSim3ERN5Eigen6MatrixIfLi3ELi3ELi0ELi3ELi3EEES4_(
        void *self, float *p1, float *p2) {
    compute_sim3_fn original = original_compute_sim3();
    sigjmp_buf back;
    if (sigsetjmp(back, 0) == 0) {
        inside_compute_sim3 = &back;
        original(self, p1, p2);
        inside_compute_sim3 = NULL;
        return;
    }
    float c1[3], c2[3], q1[9], q2[9];
    centroid(p1, c1);
    centroid(p2, c2);
    fprintf(stderr, RESCUE_LINE ": degenerate sample (spread %.3g m / %.3g m) skipped\n",
            (double)spread(p1, c1), (double)spread(p2, c2));
    fflush(stderr);
    unscorable_sample(p1, p2, q1, q2);
    original(self, q1, q2);
}
