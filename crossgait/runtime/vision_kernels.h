// The vision encoder's own vector kernels, AVX-512 where the CPU has it (scalar otherwise), each
// split over the calling thread's OpenMP team when the tensor is large enough:
//   - symmetric per-tensor int8 quantisation of fp32 activations, the int8 Linears' inputs:
//     s = max |x| / 127, q = round-half-even(x / s) in [-127, 127] (a LibTorch abs().max() plus a
//     oneDNN reorder per Linear cost about a fifth of an int8 frame, and left the encoder's other
//     thread waiting);
//   - LayerNorm that also returns max |y|, so the int8 Linear after it skips its maximum pass
//     (Debian's oneDNN 2.6 has only its reference-style "simple" LayerNorm);
//   - self-attention fused per image and head (scores, softmax and the weighted sum in one pass
//     over cache-resident tiles): oneDNN 2.6 runs the 50 x 50 x 64 products over the qkv layout
//     with its generic gemm at about half the speed, plus a separate softmax primitive.
#pragma once

#include <cstddef>
#include <cstdint>

namespace crossgait::runtime {

// max |x[i]| over n values (0 for n = 0); NaN if any value is NaN.
float max_abs(const float* x, size_t n);

// q[i] = round-half-even(x[i] * inverse_scale), saturated to [-127, 127].
void quantize_int8(const float* x, size_t n, float inverse_scale, int8_t* q);

// torch.nn.LayerNorm over each of `rows` rows of `d` values (biased variance, eps inside the
// root): y = (x - mean) / sqrt(var + eps) * gamma + beta. Returns max |y| (NaN if any y is NaN).
float layer_norm(const float* x, size_t rows, size_t d, const float* gamma, const float* beta,
                 float eps, float* y);

// softmax(q k^T / sqrt(head_dim)) v for every image and head, fp32, straight from a qkv
// projection's output [images * tokens, 3 * heads * head_dim] (q | k | v, each head's values
// together) into out [images * tokens, heads * head_dim]. Returns max |out| (NaN if any is NaN).
float self_attention(const float* qkv, size_t images, size_t tokens, size_t heads, size_t head_dim, float* out);

}  // namespace crossgait::runtime
