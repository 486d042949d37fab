#include "crossgait/runtime/vision_kernels.h"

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

__attribute__((target("avx512f"))) void quantize_avx512(const float* x, size_t n,
                                                        float inverse_scale, int8_t* q) {
  const __m512 factor = _mm512_set1_ps(inverse_scale);
  const __m512 low = _mm512_set1_ps(-127.0f), high = _mm512_set1_ps(127.0f);
  size_t i = 0;
  for (; i + 16 <= n; i += 16) {
    const __m512 v =
        _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(_mm512_loadu_ps(x + i), factor), low), high);
    // cvtps rounds in the current mode (half to even by default); the narrowing saturates.
    _mm_storeu_si128(reinterpret_cast<__m128i*>(q + i),
                     _mm512_cvtsepi32_epi8(_mm512_cvtps_epi32(v)));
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

// Values per thread at least: below it a split costs more than it saves.
constexpr size_t kGrain = 16384;
constexpr int kMaxChunks = 64;

int chunks_for(size_t n) {
  if (omp_in_parallel()) return 1;
  return static_cast<int>(
      std::clamp<size_t>(n / kGrain, 1, std::min(omp_get_max_threads(), kMaxChunks)));
}

// Calls f(begin, end, chunk) for `chunks` contiguous parts of [0, n), each (but the last) a
// multiple of `align` long, over the calling thread's OpenMP team. No num_threads clause: it
// would resize libgomp's pool, which LibTorch shares.
template <typename F>
void for_chunks(size_t n, int chunks, size_t align, const F& f) {
  if (chunks == 1) return f(size_t{0}, n, 0);
#pragma omp parallel
  {
    const int threads = omp_get_num_threads();
    for (int c = omp_get_thread_num(); c < chunks; c += threads) {
      const size_t per = (n / static_cast<size_t>(chunks) + align - 1) / align * align;
      const size_t begin = std::min(n, per * static_cast<size_t>(c));
      const size_t end = c + 1 == chunks ? n : std::min(n, begin + per);
      f(begin, end, c);
    }
  }
}

// One row: returns max |y|. Two passes for the moments (the mean first, then the squared
// deviations, as accurate as torch's), one to write.
float layer_norm_row_scalar(const float* x, size_t d, const float* gamma, const float* beta,
                            float eps, float* y) {
  float sum = 0;
  for (size_t i = 0; i < d; ++i) sum += x[i];
  const float mean = sum / static_cast<float>(d);
  float squares = 0;
  for (size_t i = 0; i < d; ++i) squares += (x[i] - mean) * (x[i] - mean);
  const float rstd = 1.0f / std::sqrt(squares / static_cast<float>(d) + eps);
  for (size_t i = 0; i < d; ++i) y[i] = (x[i] - mean) * rstd * gamma[i] + beta[i];
  return max_abs_scalar(y, d, 0.0f);
}

#if defined(__x86_64__)
__attribute__((target("avx512f"))) float layer_norm_row_avx512(const float* x, size_t d,
                                                               const float* gamma,
                                                               const float* beta, float eps,
                                                               float* y) {
  if (d % 16 != 0) return layer_norm_row_scalar(x, d, gamma, beta, eps, y);
  __m512 sum = _mm512_setzero_ps();
  for (size_t i = 0; i < d; i += 16) sum = _mm512_add_ps(sum, _mm512_loadu_ps(x + i));
  const __m512 mean = _mm512_set1_ps(_mm512_reduce_add_ps(sum) / static_cast<float>(d));
  __m512 squares = _mm512_setzero_ps();
  for (size_t i = 0; i < d; i += 16) {
    const __m512 deviation = _mm512_sub_ps(_mm512_loadu_ps(x + i), mean);
    squares = _mm512_fmadd_ps(deviation, deviation, squares);
  }
  const __m512 rstd =
      _mm512_set1_ps(1.0f / std::sqrt(_mm512_reduce_add_ps(squares) / static_cast<float>(d) + eps));
  __m512 largest = _mm512_setzero_ps();
  __mmask16 nan = 0;
  for (size_t i = 0; i < d; i += 16) {
    const __m512 normalised = _mm512_mul_ps(_mm512_sub_ps(_mm512_loadu_ps(x + i), mean), rstd);
    const __m512 v =
        _mm512_fmadd_ps(normalised, _mm512_loadu_ps(gamma + i), _mm512_loadu_ps(beta + i));
    _mm512_storeu_ps(y + i, v);
    const __m512 magnitude = _mm512_abs_ps(v);
    nan |= _mm512_cmp_ps_mask(magnitude, magnitude, _CMP_UNORD_Q);
    largest = _mm512_max_ps(largest, magnitude);
  }
  return nan ? std::nanf("") : _mm512_reduce_max_ps(largest);
}
#endif

float layer_norm_row(const float* x, size_t d, const float* gamma, const float* beta, float eps,
                     float* y) {
#if defined(__x86_64__)
  if (has_avx512()) return layer_norm_row_avx512(x, d, gamma, beta, eps, y);
#endif
  return layer_norm_row_scalar(x, d, gamma, beta, eps, y);
}

// The largest of per-chunk maxima, NaN if any is NaN.
float combine_maxima(const float* partial, int chunks) {
  float m = 0;
  for (int c = 0; c < chunks; ++c) {
    if (std::isnan(partial[c])) return partial[c];
    m = std::max(m, partial[c]);
  }
  return m;
}

}  // namespace

float layer_norm(const float* x, size_t rows, size_t d, const float* gamma, const float* beta,
                 float eps, float* y) {
  const int chunks = std::min(chunks_for(rows * d), static_cast<int>(std::max<size_t>(rows, 1)));
  float partial[kMaxChunks];
  for_chunks(rows, chunks, 1, [&](size_t begin, size_t end, int c) {
    float m = 0;
    for (size_t r = begin; r < end; ++r) {
      const float row = layer_norm_row(x + r * d, d, gamma, beta, eps, y + r * d);
      if (!(row <= m)) m = row;  // keeps a NaN
    }
    partial[c] = m;
  });
  return combine_maxima(partial, chunks);
}

float max_abs(const float* x, size_t n) {
  const int chunks = chunks_for(n);
  float partial[kMaxChunks];
  // 64-value aligned boundaries keep the vector loops on whole cache lines.
  for_chunks(n, chunks, 64, [&](size_t begin, size_t end, int c) {
    partial[c] = max_abs_serial(x + begin, end - begin);
  });
  return combine_maxima(partial, chunks);
}

void quantize_int8(const float* x, size_t n, float inverse_scale, int8_t* q) {
  for_chunks(n, chunks_for(n), 64, [&](size_t begin, size_t end, int) {
    quantize_serial(x + begin, end - begin, inverse_scale, q + begin);
  });
}

}  // namespace crossgait::runtime
