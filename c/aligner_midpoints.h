/*
 * aligner_midpoints: the master attitude at the step midpoints, compiled
 * (aligner.core.rotations.attitude_at_midpoints's local fourth-order formula on SO(3),
 * its numpy path's operations written out per step). C99, <math.h> only, no
 * allocation, no global state.
 */
#ifndef ALIGNER_MIDPOINTS_H
#define ALIGNER_MIDPOINTS_H

#ifdef __cplusplus
extern "C" {
#endif

#define ALIGNER_MIDPOINTS_OK 0
#define ALIGNER_MIDPOINTS_ERR_ARG (-1)
/* a rotation log(C_k^T C_j) of a step's stencil at or beyond 90 deg (or not finite):
 * the caller takes its general path (scipy's log map) */
#define ALIGNER_MIDPOINTS_ERR_LARGE (-2)

/* Roll, pitch, yaw (rad) at the m - 1 step midpoints (t_k + t_k+1) / 2 of the attitude
 * series rpy_rad (m, 3) row-major at the epochs t_s (m >= 4): with C_j the ZYX DCM of
 * epoch j and the four epochs j = k-1..k+2 (shifted inward at the ends), the rotation
 * vectors phi_j = log(C_k^T C_j) interpolated by the cubic through them (Lagrange, on the
 * real steps) at the midpoint, C_mid = C_k exp(phi_mid), its ZYX angles in out_rpy_rad
 * (m - 1, 3); yaw_2pi != 0: yaw in [0, 2 pi) instead of (-pi, pi]. work: 9 m doubles
 * (the epochs' DCMs). */
int aligner_attitude_midpoints(long m, const double *t_s, const double *rpy_rad, int yaw_2pi, double *work,
                               double *out_rpy_rad);

#ifdef __cplusplus
}
#endif

#endif
