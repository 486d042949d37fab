#include "crossgait/runtime/int8_quantize.h"

#include <omp.h>

#include <algorithm>
#include <cmath>

#if defined(__x86_64__)
#include <immintrin.h>
// GCC 12's intrinsics initialise their "undefined" vectors from themselves, which
// -Wmaybe-uninitialized reports wherever they inline (a known false positive).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace crossgait::runtime {

namespace {

float max_abs_scalar(const float* x, size_t n, float m) {
  for (size_t i = 0; i < n; ++i) {
    const float a = std::fabs(x[i]);
    if (!(a <= m)) m = a;  // keeps a NaN once seen
  }
  return m;
}

void quantize_scalar(const float* x, size_t n, float inverse_scale, int8_t* q) {
  for (size_t i = 0; i < n; ++i) {
    // nearbyint rounds half to even in the default rounding mode, as the vector conversion does.
    const float r = std::nearbyint(x[i] * inverse_scale);
    q[i] = static_cast<int8_t>(std::clamp(r, -127.0f, 127.0f));
  }
}

#if defined(__x86_64__)
bool has_avx512() {
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
}

__attribute__((target("avx512f"))) float max_abs_avx512(const float* x, size_t n) {
  __m512 m = _mm512_setzero_ps();
  __mmask16 nan = 0;
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512 v = _mm512_abs_ps(_mm512_loadu_ps(x + i));
    nan |= _mm512_cmp_ps_mask(v, v, _CMP_UNORD_Q);
    m = _mm512_max_ps(m, v);
  }
  if (nan) return std::nanf("");
  return max_abs_scalar(x + i, n - i, _mm512_reduce_max_ps(m));
}

__attribute__((target("avx512f"))) void quantize_avx512(const float* x, size_t n, float inverse_scale, int8_t* q) {
  const __m512 factor = _mm512_set1_ps(inverse_scale);
  const __m512 low = _mm512_set1_ps(-127.0f), high = _mm512_set1_ps(127.0f);
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512 v = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(_mm512_loadu_ps(x + i), factor), low), high);
    // cvtps rounds in the current mode (half to even by default); the narrowing saturates.
    _mm_storeu_si128(reinterpret_cast<__m128i*>(q + i), _mm512_cvtsepi32_epi8(_mm512_cvtps_epi32(v)));
  }
  quantize_scalar(x + i, n - i, inverse_scale, q + i);
}
#endif

float max_abs_serial(const float* x, size_t n) {
#if defined(__x86_64__)
  if (has_avx512()) return max_abs_avx512(x, n);
#endif
  return max_abs_scalar(x, n, 0.0f);
}

void quantize_serial(const float* x, size_t n, float inverse_scale, int8_t* q) {
#if defined(__x86_64__)
  if (has_avx512()) return quantize_avx512(x, n, inverse_scale, q);
#endif
  quantize_scalar(x, n, inverse_scale, q);
}

constexpr size_t kGrain = 16384;  // values per thread at least: below it a split costs more than it saves
constexpr int kMaxChunks = 64;

int chunks_for(size_t n) {
  if (omp_in_parallel()) return 1;
  return static_cast<int>(std::clamp<size_t>(n / kGrain, 1, std::min(omp_get_max_threads(), kMaxChunks)));
}

// Calls f(begin, end, chunk) for `chunks` contiguous parts of [0, n), over the calling thread's
// OpenMP team. No num_threads clause: it would resize libgomp's pool, which LibTorch shares.
template <typename F>
void for_chunks(size_t n, int chunks, const F& f) {
  if (chunks == 1) return f(size_t{0}, n, 0);
#pragma omp parallel
  {
    const int threads = omp_get_num_threads();
    for (int c = omp_get_thread_num(); c < chunks; c += threads) {
      // 64-value aligned boundaries keep the vector loops on whole cache lines.
      const size_t per = (n / static_cast<size_t>(chunks) + 63) / 64 * 64;
      const size_t begin = std::min(n, per * static_cast<size_t>(c));
      const size_t end = c + 1 == chunks ? n : std::min(n, begin + per);
      f(begin, end, c);
    }
  }
}

}  // namespace

float max_abs(const float* x, size_t n) {
  const int chunks = chunks_for(n);
  float partial[kMaxChunks];
  for_chunks(n, chunks, [&](size_t begin, size_t end, int c) { partial[c] = max_abs_serial(x + begin, end - begin); });
  float m = 0;
  for (int c = 0; c < chunks; ++c) {
    if (std::isnan(partial[c])) return partial[c];
    m = std::max(m, partial[c]);
  }
  return m;
}

void quantize_int8(const float* x, size_t n, float inverse_scale, int8_t* q) {
  for_chunks(n, chunks_for(n), [&](size_t begin, size_t end, int) {
    quantize_serial(x + begin, end - begin, inverse_scale, q + begin);
  });
}

}  // namespace crossgait::runtime
