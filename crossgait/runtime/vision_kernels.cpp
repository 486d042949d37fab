#include "crossgait/runtime/vision_kernels.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <vector>

#if defined(__x86_64__)
#include <immintrin.h>
// GCC 12's intrinsics initialise their "undefined" vectors from themselves, which
// -Wmaybe-uninitialized reports wherever they inline (a known false positive).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

namespace crossgait::runtime {

namespace {

// The larger of a running maximum and x; NaN once either has been NaN.
inline float larger_or_nan(float m, float x) { return std::isnan(m) || x <= m ? m : x; }

float max_abs_scalar(const float* x, size_t n, float m) {
  for (size_t i = 0; i < n; ++i) {
    const float a = std::fabs(x[i]);
    m = larger_or_nan(m, a);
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

// Chunks for n items of which each thread takes `grain` at least: 1 inside a parallel region.
int chunks_for(size_t n, size_t grain = kGrain) {
  if (omp_in_parallel()) return 1;
  return static_cast<int>(
      std::clamp<size_t>(n / grain, 1, std::min(omp_get_max_threads(), kMaxChunks)));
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
  for (int c = 0; c < chunks; ++c) m = larger_or_nan(m, partial[c]);
  return m;
}

// ---- Self-attention: softmax(q k^T / sqrt(d)) v per image and head ----

// Per thread, reused across calls: k^T (d x padded tokens) and the probabilities (tokens x padded).
struct AttentionScratch {
  std::vector<float> keys_t, probabilities;
};

AttentionScratch& attention_scratch() {
  static thread_local AttentionScratch scratch;
  return scratch;
}

// Token columns padded to whole 64-wide blocks (four AVX-512 vectors), zero past the last token.
size_t padded_tokens(size_t tokens) { return (tokens + 63) / 64 * 64; }

// One head of one image: q, k, v point at its first token's values (rows `row` floats apart), out
// at its first output (rows `out_row` apart). Returns max |out| (NaN if any is NaN).
float attention_head_scalar(const float* q, const float* k, const float* v, size_t row, size_t tokens,
                            size_t d, float scale, AttentionScratch& scratch, float* out, size_t out_row) {
  scratch.probabilities.resize(tokens);
  float* p = scratch.probabilities.data();
  float largest = 0;
  for (size_t i = 0; i < tokens; ++i) {
    float m = -INFINITY;
    for (size_t j = 0; j < tokens; ++j) {
      float dot = 0;
      for (size_t c = 0; c < d; ++c) dot += q[i * row + c] * k[j * row + c];
      p[j] = dot * scale;
      m = larger_or_nan(m, p[j]);
    }
    float sum = 0;
    for (size_t j = 0; j < tokens; ++j) sum += p[j] = std::exp(p[j] - m);
    for (size_t c = 0; c < d; ++c) {
      float value = 0;
      for (size_t j = 0; j < tokens; ++j) value += p[j] * v[j * row + c];
      value /= sum;
      out[i * out_row + c] = value;
      largest = larger_or_nan(largest, std::fabs(value));
    }
  }
  return largest;
}

#if defined(__x86_64__)
// exp(x) for the softmax's x <= 0: 2^n e^r, n = round(x log2 e), r = x - n ln 2 (ln 2 in two parts,
// so that n ln 2 is exact), e^r by a degree-6 polynomial on [-ln2/2, ln2/2] (Cephes' expf
// coefficients, within 2 ulp). scalef applies 2^n and underflows to 0. NaN stays NaN: max
// returns its second operand when either is NaN.
__attribute__((target("avx512f"))) inline __m512 exp_avx512(__m512 x) {
  x = _mm512_max_ps(_mm512_set1_ps(-104.0f), x);
  const __m512 n = _mm512_roundscale_ps(_mm512_mul_ps(x, _mm512_set1_ps(1.44269504088896341f)),
                                        _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m512 r = _mm512_fnmadd_ps(n, _mm512_set1_ps(0.693359375f), x);
  r = _mm512_fnmadd_ps(n, _mm512_set1_ps(-2.12194440e-4f), r);
  __m512 p = _mm512_set1_ps(1.9875691500e-4f);
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.3981999507e-3f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(8.3334519073e-3f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(4.1665795894e-2f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(1.6666665459e-1f));
  p = _mm512_fmadd_ps(p, r, _mm512_set1_ps(5.0000001201e-1f));
  p = _mm512_fmadd_ps(p, _mm512_mul_ps(r, r), _mm512_add_ps(r, _mm512_set1_ps(1.0f)));
  return _mm512_scalef_ps(p, n);
}

// The lanes of the 16 columns from j that are tokens.
inline __mmask16 token_lanes(size_t j, size_t tokens) {
  return j >= tokens ? __mmask16{0} : tokens - j >= 16 ? __mmask16{0xFFFF} : static_cast<__mmask16>((1u << (tokens - j)) - 1);
}

// One step of a 4-row x 64-column tile product: acc[r][w] += a[r][index] * b[16 w .. 16 w + 16).
__attribute__((target("avx512f"), always_inline)) inline void tile_step(__m512 (&acc)[4][4], const float* const (&a)[4],
                                                                       size_t index, const float* b) {
  const __m512 b0 = _mm512_loadu_ps(b), b1 = _mm512_loadu_ps(b + 16), b2 = _mm512_loadu_ps(b + 32),
               b3 = _mm512_loadu_ps(b + 48);
#pragma GCC unroll 4
  for (int r = 0; r < 4; ++r) {
    const __m512 x = _mm512_set1_ps(a[r][index]);
    acc[r][0] = _mm512_fmadd_ps(x, b0, acc[r][0]);
    acc[r][1] = _mm512_fmadd_ps(x, b1, acc[r][1]);
    acc[r][2] = _mm512_fmadd_ps(x, b2, acc[r][2]);
    acc[r][3] = _mm512_fmadd_ps(x, b3, acc[r][3]);
  }
}

__attribute__((target("avx512f"), always_inline)) inline void tile_zero(__m512 (&acc)[4][4]) {
#pragma GCC unroll 4
  for (int r = 0; r < 4; ++r) {
#pragma GCC unroll 4
    for (int w = 0; w < 4; ++w) acc[r][w] = _mm512_setzero_ps();
  }
}

// As attention_head_scalar, d a multiple of 16. Both products in blocks of 4 rows x 4 vectors (16
// accumulators); a short last row block repeats the last row and stores only the real ones.
__attribute__((target("avx512f"))) float attention_head_avx512(const float* q, const float* k, const float* v,
                                                               size_t row, size_t tokens, size_t d, float scale,
                                                               AttentionScratch& scratch, float* out,
                                                               size_t out_row) {
  const size_t width = padded_tokens(tokens);
  scratch.keys_t.resize(d * width);
  scratch.probabilities.resize(tokens * width);
  float* kt = scratch.keys_t.data();
  float* p = scratch.probabilities.data();
  for (size_t c = 0; c < d; ++c) {
    float* column = kt + c * width;
    for (size_t j = 0; j < tokens; ++j) column[j] = k[j * row + c] * scale;
    for (size_t j = tokens; j < width; ++j) column[j] = 0;
  }
  // Scores: p = q (scale k)^T.
  for (size_t i0 = 0; i0 < tokens; i0 += 4) {
    const float* qr[4];
    for (size_t r = 0; r < 4; ++r) qr[r] = q + std::min(i0 + r, tokens - 1) * row;
    for (size_t j0 = 0; j0 < width; j0 += 64) {
      __m512 acc[4][4];
      tile_zero(acc);
      for (size_t c = 0; c < d; ++c) tile_step(acc, qr, c, kt + c * width + j0);
#pragma GCC unroll 4
      for (size_t r = 0; r < 4; ++r) {
        if (i0 + r >= tokens) break;
#pragma GCC unroll 4
        for (int w = 0; w < 4; ++w) _mm512_storeu_ps(p + (i0 + r) * width + j0 + 16 * w, acc[r][w]);
      }
    }
  }
  // Softmax of each row over its tokens; the padding becomes 0 (it then adds nothing to p v).
  for (size_t i = 0; i < tokens; ++i) {
    float* pr = p + i * width;
    __m512 m = _mm512_set1_ps(-INFINITY);
    __mmask16 nan = 0;
    for (size_t j = 0; j < tokens; j += 16) {
      const __m512 s = _mm512_maskz_loadu_ps(token_lanes(j, tokens), pr + j);
      nan |= _mm512_cmp_ps_mask(s, s, _CMP_UNORD_Q);
      m = _mm512_mask_max_ps(m, token_lanes(j, tokens), s, m);
    }
    const __m512 largest = _mm512_set1_ps(nan ? std::nanf("") : _mm512_reduce_max_ps(m));
    __m512 sum = _mm512_setzero_ps();
    for (size_t j = 0; j < width; j += 16) {
      const __m512 e =
          _mm512_maskz_mov_ps(token_lanes(j, tokens), exp_avx512(_mm512_sub_ps(_mm512_loadu_ps(pr + j), largest)));
      _mm512_storeu_ps(pr + j, e);
      sum = _mm512_add_ps(sum, e);
    }
    const __m512 inverse = _mm512_set1_ps(1.0f / _mm512_reduce_add_ps(sum));
    for (size_t j = 0; j < width; j += 16) _mm512_storeu_ps(pr + j, _mm512_mul_ps(_mm512_loadu_ps(pr + j), inverse));
  }
  // out = p v, 4 rows x up to 64 values at a time.
  __m512 largest = _mm512_setzero_ps();
  __mmask16 nan = 0;
  for (size_t i0 = 0; i0 < tokens; i0 += 4) {
    const float* pr[4];
    for (size_t r = 0; r < 4; ++r) pr[r] = p + std::min(i0 + r, tokens - 1) * width;
    for (size_t c0 = 0; c0 < d; c0 += 64) {
      const size_t vectors = std::min<size_t>(4, (d - c0) / 16);
      __m512 acc[4][4];
      tile_zero(acc);
      if (vectors == 4) {
        for (size_t j = 0; j < tokens; ++j) tile_step(acc, pr, j, v + j * row + c0);
      } else {
        for (size_t j = 0; j < tokens; ++j) {
          const float* vj = v + j * row + c0;
#pragma GCC unroll 4
          for (int r = 0; r < 4; ++r) {
            const __m512 b = _mm512_set1_ps(pr[r][j]);
            for (size_t w = 0; w < vectors; ++w) acc[r][w] = _mm512_fmadd_ps(b, _mm512_loadu_ps(vj + 16 * w), acc[r][w]);
          }
        }
      }
#pragma GCC unroll 4
      for (size_t r = 0; r < 4; ++r) {
        if (i0 + r >= tokens) break;
        for (size_t w = 0; w < vectors; ++w) {
          _mm512_storeu_ps(out + (i0 + r) * out_row + c0 + 16 * w, acc[r][w]);
          const __m512 magnitude = _mm512_abs_ps(acc[r][w]);
          nan |= _mm512_cmp_ps_mask(magnitude, magnitude, _CMP_UNORD_Q);
          largest = _mm512_max_ps(largest, magnitude);
        }
      }
    }
  }
  return nan ? std::nanf("") : _mm512_reduce_max_ps(largest);
}
#endif

}  // namespace

float layer_norm(const float* x, size_t rows, size_t d, const float* gamma, const float* beta,
                 float eps, float* y) {
  const int chunks = std::min(chunks_for(rows * d), static_cast<int>(std::max<size_t>(rows, 1)));
  float partial[kMaxChunks];
  for_chunks(rows, chunks, 1, [&](size_t begin, size_t end, int c) {
    float m = 0;
    for (size_t r = begin; r < end; ++r) {
      const float row = layer_norm_row(x + r * d, d, gamma, beta, eps, y + r * d);
      m = larger_or_nan(m, row);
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

float self_attention(const float* qkv, size_t images, size_t tokens, size_t heads, size_t head_dim, float* out) {
  const size_t dim = heads * head_dim, row = 3 * dim, pairs = images * heads;
  if (pairs == 0 || tokens == 0) return 0;
  const float scale = 1.0f / std::sqrt(static_cast<float>(head_dim));
  const int chunks = chunks_for(pairs, /*grain: one head*/ 1);
  float partial[kMaxChunks];
  for_chunks(pairs, chunks, 1, [&](size_t begin, size_t end, int c) {
    auto& scratch = attention_scratch();
    float m = 0;
    for (size_t pair = begin; pair < end; ++pair) {
      const size_t image = pair / heads, head = pair % heads;
      const float* base = qkv + image * tokens * row + head * head_dim;
      float* o = out + image * tokens * dim + head * head_dim;
      float largest;
#if defined(__x86_64__)
      if (has_avx512() && head_dim % 16 == 0) {
        largest = attention_head_avx512(base, base + dim, base + 2 * dim, row, tokens, head_dim, scale, scratch, o, dim);
      } else
#endif
      {
        largest = attention_head_scalar(base, base + dim, base + 2 * dim, row, tokens, head_dim, scale, scratch, o, dim);
      }
      m = larger_or_nan(m, largest);
    }
    partial[c] = m;
  });
  return combine_maxima(partial, chunks);
}

}  // namespace crossgait::runtime
