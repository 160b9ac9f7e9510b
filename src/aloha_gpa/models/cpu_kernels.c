/* C kernels of the Mamba-1 and Mamba-2 mixers for CPU inference (see cpu_kernels.py, which
   builds this file on first use and calls it through ctypes). CLONES marks the exported kernels'
   range functions; cpu_kernels.py defines it as GCC target clones (AVX-512, AVX2, baseline) where
   supported, and it is empty otherwise. */
#ifndef CLONES
#define CLONES
#endif

#include <math.h>
#include <string.h>

#define MAX_STATE 4096  /* headdim * d_state */

/* Every helper is inlined into each kernel's target clone: compiled on its own it would be built
   for the baseline ISA, slower, and for those passing 16-float vectors with another ABI. */
#define INLINE static inline __attribute__((always_inline))

/* One token of one head's SSD recurrence: the state s (N, P) decays by exp(d a) and takes
   d x B; out = s C + d_skip x. */
INLINE void ssd_step(float *restrict s, const float *restrict x, const float *b,
                     const float *c, float d, float a, float d_skip, long P, long N,
                     float *restrict out) {
    float decay = expf(d * a);
    for (long p = 0; p < P; p++) out[p] = d_skip * x[p];
    for (long n = 0; n < N; n++) {
        float drive = d * b[n], read = c[n];
        float *restrict sn = s + n * P;
        for (long p = 0; p < P; p++) {
            sn[p] = decay * sn[p] + drive * x[p];
            out[p] += read * sn[p];
        }
    }
}

/* exp clamped to [-87, 88] (Cephes' expf: range reduction by ln 2, a degree-6 polynomial; ~1e-7 relative),
   without calls or branches so the channel loop below vectorises: n = round(x / ln 2) by adding
   1.5 * 2^23, whose low mantissa bits then hold n, and 2^n built in the exponent field. Below -87
   it returns exp(-87) ~ 1.6e-38 instead of a denormal or 0: an absolute error under 2e-38. */
INLINE float exp_clamped(float x) {
    x = x > -87.0f ? x : -87.0f;
    x = x < 88.0f ? x : 88.0f;
    float shifted = x * 1.44269504088896341f + 12582912.0f;
    float n = shifted - 12582912.0f;
    float r = x - n * 0.693359375f + n * 2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    float e = p * r * r + r + 1.0f;
    int bits;
    memcpy(&bits, &shifted, sizeof bits);
    bits = (bits - 0x4B400000 + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return e * scale;
}

INLINE float silu(float v) { return v / (1.0f + exp_clamped(-v)); }

/* 16 floats: one AVX-512 register (two AVX2 ones); unaligned loads and stores go through memcpy. */
#define LANES 16
#define PREFETCH 8  /* tokens ahead: each token's row is on its own page, out of the prefetchers' reach */
typedef float vec16 __attribute__((vector_size(64)));

INLINE vec16 load16(const float *p) { vec16 v; memcpy(&v, p, sizeof v); return v; }
INLINE void store16(float *p, vec16 v) { memcpy(p, &v, sizeof v); }

typedef int ivec16 __attribute__((vector_size(64)));

/* exp_clamped on 16 lanes, in vector operations throughout (a comparison gives a lane mask). */
INLINE vec16 exp16(vec16 x) {
    ivec16 low = x > -87.0f, high = x < 88.0f;
    x = (vec16)(((ivec16)x & low) | ((ivec16)((vec16){0} - 87.0f) & ~low));
    x = (vec16)(((ivec16)x & high) | ((ivec16)((vec16){0} + 88.0f) & ~high));
    vec16 shifted = x * 1.44269504088896341f + 12582912.0f;
    vec16 n = shifted - 12582912.0f;
    vec16 r = x - n * 0.693359375f + n * 2.12194440e-4f;
    vec16 p = r * 1.9875691500e-4f + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    vec16 e = p * r * r + r + 1.0f;
    return e * (vec16)(((ivec16)shifted - 0x4B400000 + 127) << 23);
}

INLINE vec16 silu16(vec16 v) { return v / (1.0f + exp16((vec16){0} - v)); }

/* log of 16 positive finite lanes (Cephes' logf: x = m 2^e with m in [sqrt(1/2), sqrt(2)), a
   degree-8 polynomial in m - 1; ~1e-7 relative). */
INLINE vec16 log16(vec16 x) {
    ivec16 bits = (ivec16)x, exponent = ((bits >> 23) & 0xff) - 126;
    vec16 m = (vec16)((bits & 0x007fffff) | 0x3f000000);  /* in [0.5, 1) */
    ivec16 small = m < 0.70710678f;                     /* then m -> 2m, exponent - 1 */
    exponent += small;
    m = m + (vec16)((ivec16)m & small) - 1.0f;
    vec16 z = m * m, p = m * 7.0376836292e-2f - 1.1514610310e-1f;
    p = p * m + 1.1676998740e-1f;
    p = p * m - 1.2420140846e-1f;
    p = p * m + 1.4249322787e-1f;
    p = p * m - 1.6668057665e-1f;
    p = p * m + 2.0000714765e-1f;
    p = p * m - 2.4999993993e-1f;
    p = p * m + 3.3333331174e-1f;
    vec16 e = __builtin_convertvector(exponent, vec16);
    return m + (m * z * p + e * -2.12194440e-4f - 0.5f * z) + e * 0.693359375f;
}

/* PyTorch's softplus (threshold 20): x above it, else log1p(exp(x)), the log1p taken as
   log(1 + u) corrected by the rounding of 1 + u. */
INLINE vec16 softplus16(vec16 x) {
    vec16 u = exp16(x), w = 1.0f + u;
    vec16 soft = log16(w) + (u - (w - 1.0f)) / w;
    ivec16 above = x > 20.0f;
    return (vec16)(((ivec16)x & above) | ((ivec16)soft & ~above));
}

/* Whether a head's SSD runs in register blocks of 16 channels x 16 state entries. */
INLINE int blocked(long P, long N) { return P % LANES == 0 && N % LANES == 0; }

/* A head's decays exp(dt_t a) for every token (dt strided by dt_t) into out[0 .. L). */
INLINE void decays(const float *dt, long dt_t, float a, long L, float *restrict out) {
    for (long t = 0; t < L; t++) out[t] = dt[t * dt_t] * a;
    for (long t = 0; t < L; t++) out[t] = exp_clamped(out[t]);
}

/* The causal (reverse: anti-causal) depthwise conv + SiLU of 16 channels of rows xs (token stride
   xs_t; taps strided by conv_dim, plus bias) for every token, into out[t * 16 ...]: computed
   ahead of the scan so its division's latency is off the recurrence's critical path. */
INLINE void conv_silu_block(const float *xs, long xs_t, const float *taps, const float *bias,
                            long width, long conv_dim, long L, int reverse, float *out) {
    for (long t = 0; t < L; t++) {
        long ahead = reverse ? t - PREFETCH : t + PREFETCH;
        if (ahead >= 0 && ahead < L) __builtin_prefetch(xs + ahead * xs_t);
        vec16 xv = load16(bias);
        for (long j = 0; j < width; j++) {
            long shift = width - 1 - j, source = reverse ? t + shift : t - shift;
            if (source >= 0 && source < L) xv += load16(taps + j * conv_dim) * load16(xs + source * xs_t);
        }
        store16(out + t * LANES, silu16(xv));
    }
}

/* One head's SSD for 16 channels and 16 state entries over the whole sequence, the state block
   kept in registers: s_n = decay_t s_n + dt_t x_t B_t,n, out_t = sum_n C_t,n s_n + d_skip x_t,
   y_t = scale out_t (accumulate: y_t += scale out_t), x_t read from rows xs (token stride xs_t).
   b, c point at the block's 16 state entries of token 0; final, where given, gets the state
   after the last step as final[p * n_stride + n]. */
INLINE void ssd_block(const float *xs, long xs_t, const float *b, long b_t, const float *c,
                      long c_t, const float *dt, long dt_t, const float *decay, float d_skip,
                      float scale, int accumulate, float *y, long y_t, long L, int reverse,
                      float *final, long n_stride) {
    vec16 s[LANES];
#pragma GCC unroll 16
    for (int n = 0; n < LANES; n++) s[n] = (vec16){0};
    for (long step = 0; step < L; step++) {
        long t = reverse ? L - 1 - step : step, ahead = reverse ? t - PREFETCH : t + PREFETCH;
        if (ahead >= 0 && ahead < L) __builtin_prefetch(xs + ahead * xs_t);
        vec16 xv = load16(xs + t * xs_t), dx = xv * dt[t * dt_t];
        float g = decay[t];
        const float *bt = b + t * b_t, *ct = c + t * c_t;
        vec16 acc[4] = {(vec16){0}, (vec16){0}, (vec16){0}, (vec16){0}};
#pragma GCC unroll 16
        for (int n = 0; n < LANES; n++) {
            s[n] = s[n] * g + dx * bt[n];
            acc[n & 3] += s[n] * ct[n];
        }
        vec16 out = ((acc[0] + acc[1]) + (acc[2] + acc[3]) + xv * d_skip) * scale;
        float *yt = y + t * y_t;
        store16(yt, accumulate ? load16(yt) + out : out);
    }
    if (final) {
        float lanes[LANES];
        for (int n = 0; n < LANES; n++) {
            store16(lanes, s[n]);
            for (int p = 0; p < LANES; p++) final[p * n_stride + n] = lanes[p];
        }
    }
}

/* One direction of the SSD recurrence for heads [h_begin, h_end) of every batch row.
   x[b, t, h * P + p], dt[b, t, h] (softplus applied), B, C[b, t, g * N + n] (rows strided),
   y[b, t, h * P + p] (contiguous), state[b, h, p, n] (the final state, contiguous); work holds
   L floats (a head's decays). */
CLONES
static void ssd_scan_range(const float *x, long x_b, long x_t, const float *dt, long dt_b, long dt_t,
                           const float *A, const float *B, long b_b, long b_t, const float *C, long c_b,
                           long c_t, const float *D, float *y, long y_b, long y_t, float *state,
                           long batch, long L, long H, long P, long G, long N, int reverse, float *work,
                           long h_begin, long h_end) {
    float s[MAX_STATE];
    float out[256];
    long per_group = H / G;
    for (long b = 0; b < batch; b++) {
        for (long h = h_begin; h < h_end; h++) {
            long g = h / per_group;
            float a_h = A[h];
            float d_h = D ? D[h] : 0.0f;
            const float *xh = x + b * x_b + h * P, *dh = dt + b * dt_b + h;
            const float *bh = B + b * b_b + g * N, *ch = C + b * c_b + g * N;
            float *yh = y + b * y_b + h * P, *final = state + (b * H + h) * P * N;
            if (blocked(P, N)) {
                decays(dh, dt_t, a_h, L, work);
                for (long p0 = 0; p0 < P; p0 += LANES)
                    for (long n0 = 0; n0 < N; n0 += LANES)
                        ssd_block(xh + p0, x_t, bh + n0, b_t, ch + n0, c_t, dh, dt_t,
                                  work, n0 ? 0.0f : d_h, 1.0f, n0 > 0, yh + p0, y_t, L, reverse,
                                  final + p0 * N + n0, N);
                continue;
            }
            memset(s, 0, sizeof(float) * (size_t)(N * P));
            for (long step = 0; step < L; step++) {
                long t = reverse ? L - 1 - step : step;
                ssd_step(s, xh + t * x_t, bh + t * b_t, ch + t * c_t, dh[t * dt_t], a_h, d_h, P, N, out);
                memcpy(yh + t * y_t, out, sizeof(float) * (size_t)P);
            }
            for (long p = 0; p < P; p++)
                for (long n = 0; n < N; n++) final[p * N + n] = s[n * P + p];
        }
    }
}

/* The Mamba-1 selective scan for channels [d_begin, d_end) of every batch row: h (N, channels) per
   row, h_t = exp(delta_t A) h_prev + delta_t u_t B_t, y_t = sum_n C_t,n h_t,n. u, delta, y rows
   (b, t, channel) and B, C rows (b, t, n), each with its own strides; At is A transposed,
   (N, d_inner) contiguous;
   ``work`` holds N * channels floats. */
CLONES
static void selective_scan_range(const float *u, long u_b, long u_t, const float *delta, long dl_b,
                                 long dl_t, const float *At, const float *B, long b_b, long b_t,
                                 const float *C, long c_b, long c_t, float *y, long y_b, long y_t,
                                 float *work, long batch, long L, long d_inner, long N, int reverse,
                                 long d_begin, long d_end) {
    long width = d_end - d_begin;
    for (long b = 0; b < batch; b++) {
        memset(work, 0, sizeof(float) * (size_t)(N * width));
        for (long step = 0; step < L; step++) {
            long t = reverse ? L - 1 - step : step;
            const float *restrict ut = u + b * u_b + t * u_t + d_begin;
            const float *restrict dl = delta + b * dl_b + t * dl_t + d_begin;
            const float *bt = B + b * b_b + t * b_t, *ct = C + b * c_b + t * c_t;
            float *restrict yt = y + b * y_b + t * y_t + d_begin;
            for (long d = 0; d < width; d++) yt[d] = 0.0f;
            for (long n = 0; n < N; n++) {
                const float *restrict an = At + n * d_inner + d_begin;
                float *restrict hn = work + n * width;
                float bn = bt[n], cn = ct[n];
                for (long d = 0; d < width; d++) {
                    hn[d] = exp_clamped(dl[d] * an[d]) * hn[d] + dl[d] * ut[d] * bn;
                    yt[d] += cn * hn[d];
                }
            }
        }
    }
}

/* The causal depthwise conv (reverse: anti-causal) of channel block [c0, c0 + count) at token t
   of rows xbc (token stride x_t), plus bias, through SiLU, into out[0 .. count). */
INLINE void conv_silu(const float *xbc, long x_t, long L, long t, int reverse, long c0,
                      long count, const float *taps, const float *bias, long width,
                      long conv_dim, float *restrict out) {
    for (long c = 0; c < count; c++) out[c] = bias[c0 + c];
    for (long j = 0; j < width; j++) {
        long shift = width - 1 - j, source = reverse ? t + shift : t - shift;
        if (source < 0 || source >= L) continue;
        const float *restrict row = xbc + source * x_t + c0, *restrict tap = taps + j * conv_dim + c0;
        for (long c = 0; c < count; c++) out[c] += tap[c] * row[c];
    }
    for (long c = 0; c < count; c++) out[c] = silu(out[c]);
}

/* A bidirectional (directions = 2) or causal Mamba-2 mixer's scans for heads [h_begin, h_end) of
   every batch row, from the in_proj rows xbc[b, t, conv_dim] (x, then B, then C): per direction
   the depthwise conv + SiLU (direction 1 anti-causal: the flipped sequence's causal conv), the SSD
   recurrence (direction 1 from the last token) with dt[dir, b, t, h] (softplus applied) and the D
   skip; y[b, t, h * P + p] gets the mean of the directions. taps (dir, width, conv_dim), bias
   (dir, conv_dim), A and D (dir, H); work holds L * (2 * G * N + 17) floats. */
CLONES
static void mamba2_scans_range(const float *xbc, long x_b, long x_t, const float *dt, const float *taps,
                               const float *bias, const float *A, const float *D, float *y, long y_b,
                               long y_t, float *work, long batch, long L, long H, long P, long G,
                               long N, long width, int directions, long h_begin, long h_end) {
    float s[MAX_STATE], x[256], out[256];
    long per_group = H / G, conv_dim = H * P + 2 * G * N, bc = 2 * G * N;
    float scale = 1.0f / (float)directions, *decay = work + L * bc, *x_block = decay + L;
    for (long b = 0; b < batch; b++) {
        const float *rows = xbc + b * x_b;
        for (int dir = 0; dir < directions; dir++) {
            const float *tp = taps + dir * width * conv_dim, *bs = bias + dir * conv_dim;
            for (long t = 0; t < L; t++)
                conv_silu(rows, x_t, L, t, dir, H * P, bc, tp, bs, width, conv_dim, work + t * bc);
            for (long h = h_begin; h < h_end; h++) {
                long g = h / per_group;
                float a_h = A[dir * H + h], d_h = D[dir * H + h];
                const float *dh = dt + (dir * batch + b) * L * H + h;
                float *yh = y + b * y_b + h * P;
                if (blocked(P, N)) {
                    decays(dh, H, a_h, L, decay);
                    for (long p0 = 0; p0 < P; p0 += LANES) {
                        long c0 = h * P + p0;
                        conv_silu_block(rows + c0, x_t, tp + c0, bs + c0, width, conv_dim, L, dir, x_block);
                        for (long n0 = 0; n0 < N; n0 += LANES)
                            ssd_block(x_block, LANES, work + g * N + n0, bc, work + G * N + g * N + n0, bc,
                                      dh, H, decay, n0 ? 0.0f : d_h, scale, dir > 0 || n0 > 0, yh + p0,
                                      y_t, L, dir, NULL, 0);
                    }
                    continue;
                }
                memset(s, 0, sizeof(float) * (size_t)(N * P));
                for (long step = 0; step < L; step++) {
                    long t = dir ? L - 1 - step : step;
                    conv_silu(rows, x_t, L, t, dir, h * P, P, tp, bs, width, conv_dim, x);
                    const float *bt = work + t * bc + g * N, *ct = work + t * bc + G * N + g * N;
                    ssd_step(s, x, bt, ct, dh[t * H], a_h, d_h, P, N, out);
                    float *restrict yt = yh + t * y_t;
                    if (dir == 0)
                        for (long p = 0; p < P; p++) yt[p] = scale * out[p];
                    else
                        for (long p = 0; p < P; p++) yt[p] += scale * out[p];
                }
            }
        }
    }
}

/* bfloat16 <-> float32 for 16 values: bfloat16 is the high half of a float32; the narrowing
   rounds to nearest even (NaN stays NaN), as PyTorch's conversion does. */
typedef unsigned short u16x16 __attribute__((vector_size(32)));
typedef unsigned int u32x16 __attribute__((vector_size(64)));

INLINE vec16 load_bf16(const unsigned short *p) {
    u16x16 half;
    memcpy(&half, p, sizeof half);
    return (vec16)(__builtin_convertvector(half, u32x16) << 16);
}

INLINE void store_bf16(unsigned short *p, vec16 v) {
    u32x16 bits = (u32x16)v, rounded = (bits + 0x7fffu + ((bits >> 16) & 1u)) >> 16;
    u32x16 nan = (bits & 0x7fffffffu) > 0x7f800000u;
    u16x16 half = __builtin_convertvector((rounded & ~nan) | (0x7fc0u & nan), u16x16);
    memcpy(p, &half, sizeof half);
}

/* Mamba-2's gated RMSNorm for tokens [t_begin, t_end) of every batch row: per group of ``group``
   channels (a multiple of 16), g = y * silu(z), out = g / sqrt(mean(g^2) + eps) * weight. y (b, t, d)
   contiguous float32; z rows strided, float32 or (z_bf16) bfloat16; out (b, t, d) contiguous,
   float32 or (out_bf16) bfloat16; work holds d floats. */
CLONES
static void gated_rms_norm_range(const float *y, const void *z, long z_b, long z_t, int z_bf16,
                                 const float *weight, float eps, void *out, int out_bf16, long batch,
                                 long L, long d, long group, float *work, long t_begin, long t_end) {
    for (long b = 0; b < batch; b++) {
        for (long t = t_begin; t < t_end; t++) {
            const float *yt = y + (b * L + t) * d;
            long offset = b * z_b + t * z_t, row = (b * L + t) * d;
            for (long c = 0; c < d; c += LANES) {
                vec16 gate = z_bf16 ? load_bf16((const unsigned short *)z + offset + c)
                                    : load16((const float *)z + offset + c);
                store16(work + c, load16(yt + c) * silu16(gate));
            }
            for (long first = 0; first < d; first += group) {
                vec16 squares[4] = {(vec16){0}, (vec16){0}, (vec16){0}, (vec16){0}};
                for (long c = first; c < first + group; c += LANES) {
                    vec16 g = load16(work + c);
                    squares[(c / LANES) & 3] += g * g;
                }
                vec16 total = (squares[0] + squares[1]) + (squares[2] + squares[3]);
                float sum = 0.0f;
                for (int i = 0; i < LANES; i++) sum += total[i];
                float scale = 1.0f / sqrtf(sum / (float)group + eps);
                for (long c = first; c < first + group; c += LANES) {
                    vec16 normed = load16(work + c) * scale * load16(weight + c);
                    if (out_bf16)
                        store_bf16((unsigned short *)out + row + c, normed);
                    else
                        store16((float *)out + row + c, normed);
                }
            }
        }
    }
}

/* A row's 16 values at column c as float32, from float32 or (bf16) bfloat16 rows. */
INLINE vec16 load_row(const void *rows, long offset, int bf16) {
    return bf16 ? load_bf16((const unsigned short *)rows + offset) : load16((const float *)rows + offset);
}

/* The Mamba-1 mixer's depthwise convs + SiLU for channels [d_begin, d_end) (multiples of 16):
   direction 0 causal, direction 1 anti-causal (the flipped sequence's causal conv), from x rows
   (b, t, channel; float32 or bfloat16, strided) into out (dir, b, t, d) float32; taps (dir,
   width, d), bias (dir, d). */
CLONES
static void mamba1_conv_range(const void *x, long x_b, long x_t, int x_bf16, const float *taps,
                              const float *bias, float *out, long batch, long L, long d, long width,
                              int directions, long d_begin, long d_end) {
    for (int dir = 0; dir < directions; dir++) {
        const float *tp = taps + dir * width * d, *bs = bias + dir * d;
        for (long b = 0; b < batch; b++) {
            float *rows = out + (dir * batch + b) * L * d;
            for (long c = d_begin; c < d_end; c += LANES) {
                for (long t = 0; t < L; t++) {
                    vec16 xv = load16(bs + c);
                    for (long j = 0; j < width; j++) {
                        long shift = width - 1 - j, source = dir ? t + shift : t - shift;
                        if (source >= 0 && source < L)
                            xv += load16(tp + j * d + c) * load_row(x, b * x_b + source * x_t + c, x_bf16);
                    }
                    store16(rows + t * d + c, silu16(xv));
                }
            }
        }
    }
}

/* The Mamba-1 mixer's selective scans for channels [d_begin, d_end) (multiples of 16), N <= 16
   state entries, both directions (direction 1 from the last token), each 16-channel block's
   state kept in registers: per direction delta = softplus(delta_raw + delta_bias),
   h_t = exp(delta A) h + delta u B_t, y_t = C_t h_t + D u_t; then y = mean over directions times
   silu(z). u, delta_raw (dir, b, t, d) and bc (dir, b, t, bc_width; B at column b_col, C at
   c_col) contiguous float32; At (dir, N, d), D and delta_bias (dir, d); z rows strided, float32
   or (z_bf16) bfloat16; y (b, t, d) float32. */
CLONES
static void mamba1_scans_range(const float *u, const float *delta, const float *delta_bias,
                               const float *At, const float *bc, long bc_width, long b_col, long c_col,
                               const float *D, const void *z, long z_b, long z_t, int z_bf16, float *y,
                               long batch, long L, long d, long N, int directions, long d_begin,
                               long d_end) {
    float scale = 1.0f / (float)directions;
    for (long b = 0; b < batch; b++) {
        for (long c = d_begin; c < d_end; c += LANES) {
            for (int dir = 0; dir < directions; dir++) {
                long row0 = (dir * batch + b) * L;
                const float *a = At + dir * N * d + c;
                vec16 bias = load16(delta_bias + dir * d + c), skip = load16(D + dir * d + c);
                vec16 s[LANES];
#pragma GCC unroll 16
                for (int n = 0; n < LANES; n++) s[n] = (vec16){0};
                for (long step = 0; step < L; step++) {
                    long t = dir ? L - 1 - step : step, row = (row0 + t) * d + c;
                    long ahead = dir ? t - PREFETCH : t + PREFETCH;
                    if (ahead >= 0 && ahead < L) {  /* rows d apart: out of the prefetchers' reach */
                        long next = (row0 + ahead) * d + c;
                        __builtin_prefetch(delta + next);
                        __builtin_prefetch(u + next);
                        __builtin_prefetch(y + (b * L + ahead) * d + c);
                    }
                    vec16 dl = softplus16(load16(delta + row) + bias), uu = load16(u + row), du = dl * uu;
                    const float *bt = bc + (row0 + t) * bc_width + b_col, *ct = bt - b_col + c_col;
                    vec16 acc[4] = {(vec16){0}, (vec16){0}, (vec16){0}, (vec16){0}};
#pragma GCC unroll 16
                    for (int n = 0; n < LANES; n++) {
                        if (n < N) {
                            s[n] = exp16(dl * load16(a + n * d)) * s[n] + du * bt[n];
                            acc[n & 3] += s[n] * ct[n];
                        }
                    }
                    vec16 out = ((acc[0] + acc[1]) + (acc[2] + acc[3]) + skip * uu) * scale;
                    float *yt = y + (b * L + t) * d + c;
                    if (dir > 0) out += load16(yt);
                    if (dir == directions - 1) out *= silu16(load_row(z, b * z_b + t * z_t + c, z_bf16));
                    store16(yt, out);
                }
            }
        }
    }
}

/* The exported kernels: each splits its heads, channels or tokens into ``threads`` ranges run in
   parallel by OpenMP (the runtime PyTorch has loaded, whose threads are already awake; compiled
   without OpenMP the ranges run one after another). ``work`` holds ``work_stride`` floats per
   range. */
#define PARALLEL_RANGES(count, threads, call)                                             \
    _Pragma("omp parallel for num_threads(threads) schedule(static, 1)")                 \
    for (int part = 0; part < threads; part++) {                                          \
        long begin = (count) * part / threads, end = (count) * (part + 1) / threads;      \
        call;                                                                             \
    }

void ssd_scan(const float *x, long x_b, long x_t, const float *dt, long dt_b, long dt_t,
              const float *A, const float *B, long b_b, long b_t, const float *C, long c_b, long c_t,
              const float *D, float *y, long y_b, long y_t, float *state,
              long batch, long L, long H, long P, long G, long N, int reverse,
              float *work, long work_stride, int threads) {
    PARALLEL_RANGES(H, threads,
                    ssd_scan_range(x, x_b, x_t, dt, dt_b, dt_t, A, B, b_b, b_t, C, c_b, c_t, D, y, y_b,
                                   y_t, state, batch, L, H, P, G, N, reverse,
                                   work + part * work_stride, begin, end))
}

void selective_scan(const float *u, long u_b, long u_t, const float *delta, long dl_b, long dl_t,
                    const float *At, const float *B, long b_b, long b_t, const float *C, long c_b,
                    long c_t, float *y, long y_b, long y_t, long batch, long L, long d_inner,
                    long N, int reverse, float *work, long work_stride, int threads) {
    PARALLEL_RANGES(d_inner, threads,
                    selective_scan_range(u, u_b, u_t, delta, dl_b, dl_t, At, B, b_b, b_t, C, c_b,
                                         c_t, y, y_b, y_t, work + part * work_stride, batch, L,
                                         d_inner, N, reverse, begin, end))
}

void mamba2_scans(const float *xbc, long x_b, long x_t, const float *dt, const float *taps,
                  const float *bias, const float *A, const float *D, float *y, long y_b, long y_t,
                  long batch, long L, long H, long P, long G, long N, long width, int directions,
                  float *work, long work_stride, int threads) {
    PARALLEL_RANGES(H, threads,
                    mamba2_scans_range(xbc, x_b, x_t, dt, taps, bias, A, D, y, y_b, y_t,
                                       work + part * work_stride, batch, L, H, P, G, N, width,
                                       directions, begin, end))
}

void mamba1_conv(const void *x, long x_b, long x_t, int x_bf16, const float *taps, const float *bias,
                 float *out, long batch, long L, long d, long width, int directions, int threads) {
    PARALLEL_RANGES(d / LANES, threads,
                    mamba1_conv_range(x, x_b, x_t, x_bf16, taps, bias, out, batch, L, d, width,
                                      directions, begin * LANES, end * LANES))
}

void mamba1_scans(const float *u, const float *delta, const float *delta_bias, const float *At,
                  const float *bc, long bc_width, long b_col, long c_col, const float *D, const void *z,
                  long z_b, long z_t, int z_bf16, float *y, long batch, long L, long d, long N,
                  int directions, int threads) {
    PARALLEL_RANGES(d / LANES, threads,
                    mamba1_scans_range(u, delta, delta_bias, At, bc, bc_width, b_col, c_col, D, z, z_b,
                                       z_t, z_bf16, y, batch, L, d, N, directions, begin * LANES,
                                       end * LANES))
}

void gated_rms_norm(const float *y, const void *z, long z_b, long z_t, int z_bf16,
                    const float *weight, float eps, void *out, int out_bf16, long batch, long L, long d,
                    long group, float *work, long work_stride, int threads) {
    PARALLEL_RANGES(L, threads,
                    gated_rms_norm_range(y, z, z_b, z_t, z_bf16, weight, eps, out, out_bf16, batch, L,
                                         d, group, work + part * work_stride, begin, end))
}
