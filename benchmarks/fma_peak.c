/* One core's fp32 FMA peak, the denominator the matmul rates are read against.
 *
 *   gcc -O3 -march=native -o /tmp/fma_peak benchmarks/fma_peak.c && taskset -c 0 /tmp/fma_peak
 *
 * 12 independent accumulators (more than FMA latency × FMA ports on current x86 cores) of
 * 512-bit and of 256-bit vectors, 2·10⁸ FMAs each; prints GFLOP/s (an FMA is 2 FLOP per lane).
 * On 2026-12-24's AVX-512 EPYC (CPU family 26): 150–190 GFLOP/s with zmm, 72 with ymm, where
 * MKL's matmuls ran at 66–75 (its AVX2 code) and oneDNN's at up to ~190 (benchmarks/matmul.py);
 * on that day's fifth VM of the same type 261 (ymm 132), oneDNN's peak in learner.py 194–273.
 * On a CPU without AVX-512: gcc -O3 -mavx2 -mfma -DNO_AVX512 (ymm only). */
#include <immintrin.h>
#include <stdio.h>
#include <time.h>

#define ACC 12
#define REPS 200000000L

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(void) {
    float lanes[16], sum = 0.0f;
#ifndef NO_AVX512
    __m512 z[ACC], zb = _mm512_set1_ps(1.0000001f), zc = _mm512_set1_ps(1e-7f);
    for (int i = 0; i < ACC; i++) z[i] = _mm512_set1_ps((float)i);
    double t = now();
    for (long k = 0; k < REPS; k++)
        for (int i = 0; i < ACC; i++) z[i] = _mm512_fmadd_ps(z[i], zb, zc);
    double dt = now() - t;
    for (int i = 0; i < ACC; i++) sum += _mm512_reduce_add_ps(z[i]);
    printf("AVX-512 FMA: %.1f GFLOP/s\n", REPS * ACC * 16.0 * 2 / dt / 1e9);
#endif
    __m256 y[ACC], yb = _mm256_set1_ps(1.0000001f), yc = _mm256_set1_ps(1e-7f);
    for (int i = 0; i < ACC; i++) y[i] = _mm256_set1_ps((float)i);
    double t2 = now();
    for (long k = 0; k < REPS; k++)
        for (int i = 0; i < ACC; i++) y[i] = _mm256_fmadd_ps(y[i], yb, yc);
    double dt2 = now() - t2;
    for (int i = 0; i < ACC; i++) {
        _mm256_storeu_ps(lanes, y[i]);
        for (int j = 0; j < 8; j++) sum += lanes[j];
    }
    printf("AVX2 FMA:    %.1f GFLOP/s\n", REPS * ACC * 8.0 * 2 / dt2 / 1e9);
    return sum == 12345.0f; /* keep the sums live */
}
