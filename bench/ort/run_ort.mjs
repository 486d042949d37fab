// ONNX Runtime (CPU, MLAS) on an encoder that bench/ort/export_encoder.py wrote, for
// `crossgait bench runtime`. Prints "key value" lines as bench/runtime_bench.py does.
//
// usage: node run_ort.mjs DIR fp32|int8 THREADS RUNS REPEATS
//
// One session, intra-op threads THREADS, sequential execution, every graph optimisation; warm-up
// of 10 runs, then REPEATS repetitions of RUNS runs each: vision_p50 is the median over the
// repetitions of each one's p50 (ms). The output is checked against PyTorch's fp32 output on the
// same inputs: the lowest per-token cosine and the largest absolute error.
import { readFileSync } from "node:fs";
import { join } from "node:path";
import { performance } from "node:perf_hooks";
import ort from "onnxruntime-node";

const [dir, precision, threadsText, runsText, repeatsText] = process.argv.slice(2);
if (!dir || !["fp32", "int8"].includes(precision)) {
  console.error("usage: node run_ort.mjs DIR fp32|int8 THREADS RUNS REPEATS");
  process.exit(2);
}
const threads = Number(threadsText), runs = Number(runsText), repeats = Number(repeatsText);
const shapes = JSON.parse(readFileSync(join(dir, "inputs.json"), "utf8"));
const floats = (name) => {
  const b = readFileSync(join(dir, name + ".bin"));
  return new Float32Array(b.buffer, b.byteOffset, b.byteLength / 4);
};

const session = await ort.InferenceSession.create(join(dir, `encoder_${precision}.onnx`), {
  intraOpNumThreads: threads,
  interOpNumThreads: 1,
  executionMode: "sequential",
  graphOptimizationLevel: "all",
});
const feeds = {
  patches: new ort.Tensor("float32", floats("patches"), shapes.patches),
  pos: new ort.Tensor("float32", floats("pos"), shapes.pos),
};

const out = (await session.run(feeds)).kv.data;
const reference = floats("reference");
const [, tokens, width] = shapes.reference;
let minCosine = 1, maxAbs = 0;
for (let t = 0; t < tokens; ++t) {
  let dot = 0, a2 = 0, b2 = 0;
  for (let i = t * width; i < (t + 1) * width; ++i) {
    dot += out[i] * reference[i];
    a2 += out[i] * out[i];
    b2 += reference[i] * reference[i];
    maxAbs = Math.max(maxAbs, Math.abs(out[i] - reference[i]));
  }
  minCosine = Math.min(minCosine, dot / Math.sqrt(a2 * b2));
}

for (let k = 0; k < 10; ++k) await session.run(feeds);
const median = (v) => {
  const s = [...v].sort((a, b) => a - b);
  return s.length % 2 ? s[(s.length - 1) / 2] : (s[s.length / 2 - 1] + s[s.length / 2]) / 2;
};
const percentile = (v, q) => {  // nearest rank, as runtime_bench.cpp
  const s = [...v].sort((a, b) => a - b);
  return s[Math.min(Math.max(Math.ceil((q / 100) * s.length), 1), s.length) - 1];
};
const p50s = [];
for (let r = 0; r < repeats; ++r) {
  const times = [];
  for (let k = 0; k < runs; ++k) {
    const start = performance.now();
    await session.run(feeds);
    times.push(performance.now() - start);
  }
  p50s.push(percentile(times, 50));
}
console.log("vision_p50", median(p50s));
console.log("min_token_cosine", minCosine);
console.log("max_abs_error", maxAbs);
console.log("peak_rss_mib", process.resourceUsage().maxRSS / 1024);
console.log("ort_version", ort.env.versions?.common ?? "unknown");
