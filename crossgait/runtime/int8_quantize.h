// Symmetric per-tensor int8 quantisation of fp32 activations, the vision encoder's int8 inputs:
// s = max |x| / 127, q = round-half-even(x / s) in [-127, 127]. One pass for the maximum and one
// for the conversion, AVX-512 where the CPU has it, each split over the calling thread's OpenMP
// team when the tensor is large enough (a LibTorch abs().max() plus a oneDNN reorder per Linear
// cost about a fifth of an int8 frame, and left the encoder's other thread waiting).
#pragma once

#include <cstddef>
#include <cstdint>

namespace crossgait::runtime {

// max |x[i]| over n values (0 for n = 0); NaN if any value is NaN.
float max_abs(const float* x, size_t n);

// q[i] = round-half-even(x[i] * inverse_scale), saturated to [-127, 127].
void quantize_int8(const float* x, size_t n, float inverse_scale, int8_t* q);

}  // namespace crossgait::runtime
