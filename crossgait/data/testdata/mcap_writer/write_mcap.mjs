#!/usr/bin/env node
// Writes a ROS 2 MCAP recording (profile "ros2", CDR messages, "ros2msg" schemas) with known
// values, as the independent truth for crossgait's MCAP reader tests (mcap_reader_test.cpp).
//
//   node write_mcap.mjs OUT.mcap [--compression none|zstd|lz4] [--unchunked] [--no-summary]
//       [--no-statistics] [--big-endian] [--unknown-record] [--chunk-size BYTES] [--small]
//
// Beside OUT.mcap it writes OUT.mcap.expected.txt: one line per message of the five read topics,
// in file order, holding every value as JavaScript prints it (shortest round-trip decimal), so
// the C++ test compares against what was written, not against its own re-computation.
// Pixels follow pixel() below, which the C++ test reproduces.
import { CdrWriter, EncapsulationKind } from "@foxglove/cdr";
import { McapWriter } from "@mcap/core";
import zstd from "@foxglove/wasm-zstd";
import lz4 from "lz4js";
import pngjs from "pngjs";
import { writeFileSync } from "node:fs";

// The ROS 2 message definitions (common_interfaces), verbatim: rosbag2 embeds this text.
const MSG = {
  "builtin_interfaces/Time": `# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9).
uint32 nanosec
`,
  "std_msgs/Header": `# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id
`,
  "geometry_msgs/Quaternion": `# This represents an orientation in free space in quaternion form.

float64 x 0
float64 y 0
float64 z 0
float64 w 1
`,
  "geometry_msgs/Vector3": `# This represents a vector in free space.

# This is semantically different than a point.
# A vector is always anchored at the origin.
# When a transform is applied to a vector, only the rotational component is applied.

float64 x
float64 y
float64 z
`,
  "geometry_msgs/Vector3Stamped": `# This represents a Vector3 with reference coordinate frame and timestamp

# Note that this follows vector semantics with it always anchored at the origin,
# so the rotational elements of a transform are the only parts applied when transforming.

std_msgs/Header header
Vector3 vector
`,
  "sensor_msgs/Imu": `# This is a message to hold data from an IMU (Inertial Measurement Unit)
#
# Accelerations should be in m/s^2 (not in g's), and rotational velocity should be in rad/sec
#
# If the covariance of the measurement is known, it should be filled in (if all you know is the
# variance of each measurement, e.g. from the datasheet, just put those along the diagonal)
# A covariance matrix of all zeros will be interpreted as "covariance unknown", and to use the
# data a covariance will have to be assumed or gotten from some other source
#
# If you have no estimate for one of the data elements (e.g. your IMU doesn't produce an
# orientation estimate), please set element 0 of the associated covariance matrix to -1
# If you are interpreting this message, please check for a value of -1 in the first element of each
# covariance matrix, and disregard the associated estimate.

std_msgs/Header header

geometry_msgs/Quaternion orientation
float64[9] orientation_covariance # Row major about x, y, z axes

geometry_msgs/Vector3 angular_velocity
float64[9] angular_velocity_covariance # Row major about x, y, z axes

geometry_msgs/Vector3 linear_acceleration
float64[9] linear_acceleration_covariance # Row major x, y z
`,
  "sensor_msgs/JointState": `# This is a message that holds data to describe the state of a set of torque controlled joints.
#
# The state of each joint (revolute or prismatic) is defined by:
#  * the position of the joint (rad or m),
#  * the velocity of the joint (rad/s or m/s) and
#  * the effort that is applied in the joint (Nm or N).
#
# Each joint is uniquely identified by its name
# The header specifies the time at which the joint states were recorded. All the joint states
# in one message have to be recorded at the same time.
#
# This message consists of a multiple arrays, one for each part of the joint state.
# The goal is to make each of the fields optional. When e.g. your joints have no
# effort associated with them, you can leave the effort array empty.
#
# All arrays in this message should have the same size, or be empty.
# This is the only way to uniquely associate the joint name with the correct
# states.

std_msgs/Header header

string[] name
float64[] position
float64[] velocity
float64[] effort
`,
  "sensor_msgs/Image": `# This message contains an uncompressed image
# (0, 0) is at top-left corner of image

std_msgs/Header header # Header timestamp should be acquisition time of image
                             # Header frame_id should be optical frame of camera
                             # origin of frame should be optical center of cameara
                             # +x should point to the right in the image
                             # +y should point down in the image
                             # +z should point into to plane of the image
                             # If the frame_id here and the frame_id of the CameraInfo
                             # message associated with the image conflict
                             # the behavior is undefined

uint32 height                # image height, that is, number of rows
uint32 width                 # image width, that is, number of columns

# The legal values for encoding are in file include/sensor_msgs/image_encodings.hpp
# If you want to standardize a new string format, join
# ros-users@lists.ros.org and send an email proposing a new encoding.

string encoding       # Encoding of pixels -- channel meaning, ordering, size
                      # taken from the list of strings in include/sensor_msgs/image_encodings.hpp

uint8 is_bigendian    # is this data bigendian?
uint32 step           # Full row length in bytes
uint8[] data          # actual matrix data, size is (step * rows)
`,
  "sensor_msgs/CompressedImage": `# This message contains a compressed image.

std_msgs/Header header # Header timestamp should be acquisition time of image
                             # Header frame_id should be optical frame of camera
                             # origin of frame should be optical center of cameara
                             # +x should point to the right in the image
                             # +y should point down in the image
                             # +z should point into to plane of the image

string format                # Specifies the format of the data
                             # Acceptable values differ by the image transport used:
                             # - compressed_image_transport:
                             #     ORIG_PIXFMT; CODEC compressed [COMPRESSED_PIXFMT]
                             #   where:
                             #   - ORIG_PIXFMT is pixel format of the raw image, i.e.
                             #     the content of sensor_msgs/Image/encoding with
                             #     values from include/sensor_msgs/image_encodings.h
                             #   - CODEC is one of [jpeg, png, tiff]
                             #   - COMPRESSED_PIXFMT is only appended for color images
                             #     and is the pixel format used by the compression
                             #     algorithm. Valid values for jpeg encoding are:
                             #     [bgr8, rgb8]. Valid values for png encoding are:
                             #     [bgr8, rgb8, bgr16, rgb16].
                             #   If the field is empty or does not correspond to the
                             #   above pattern, the image is treated as bgr8 or mono8
                             #   jpeg image (depending on the number of channels).
                             # - compressed_depth_image_transport:
                             #     ORIG_PIXFMT; compressedDepth CODEC
                             #   where:
                             #   - ORIG_PIXFMT is pixel format of the raw image, i.e.
                             #     the content of sensor_msgs/Image/encoding with
                             #     values from include/sensor_msgs/image_encodings.h
                             #     It is usually one of [16UC1, 32FC1].
                             #   - CODEC is one of [png, rvl]
                             #   If the field is empty or does not correspond to the
                             #   above pattern, the image is treated as png image.
                             # - Other image transports can store whatever values they
                             #   need for successful decoding of the image. Refer to
                             #   documentation of the other transports for details.

uint8[] data                 # Compressed image buffer
`,
};

const SEP = "\n" + "=".repeat(80) + "\n";
// rosbag2's "ros2msg" schema: the type's own text, then each dependency after a separator line.
function schemaText(type, deps) {
  let text = MSG[type];
  for (const dep of deps) text += `${SEP}MSG: ${dep}\n${MSG[dep]}`;
  return new TextEncoder().encode(text);
}

function parseArgs(argv) {
  const opts = {
    out: undefined, compression: "none", chunked: true, summary: true, statistics: true,
    bigEndian: false, unknownRecord: false, chunkSize: 4096, small: false,
  };
  for (let i = 0; i < argv.length; ++i) {
    const a = argv[i];
    if (a === "--compression") opts.compression = argv[++i];
    else if (a === "--unchunked") opts.chunked = false;
    else if (a === "--no-summary") opts.summary = false;
    else if (a === "--no-statistics") opts.statistics = false;
    else if (a === "--big-endian") opts.bigEndian = true;
    else if (a === "--unknown-record") opts.unknownRecord = true;
    else if (a === "--chunk-size") opts.chunkSize = Number(argv[++i]);
    else if (a === "--small") opts.small = true;
    else if (!a.startsWith("--") && opts.out === undefined) opts.out = a;
    else throw new Error(`unknown argument ${a}`);
  }
  if (opts.out === undefined) throw new Error("usage: write_mcap.mjs OUT.mcap [options]");
  if (!["none", "zstd", "lz4"].includes(opts.compression)) {
    throw new Error(`unknown compression ${opts.compression}`);
  }
  return opts;
}

// The test image pattern, frame k, pixel (x, y), as RGB. mcap_reader_test.cpp has the same.
function pixel(k, x, y) {
  return [(x * 20 + k * 7) & 255, (y * 30 + k * 11) & 255, (x * y + k * 13) & 255];
}
function gray(k, x, y) {
  return (x * 10 + y * 20 + k * 5) & 255;
}

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; ++n) {
    let c = n;
    for (let k = 0; k < 8; ++k) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();
function crc32(bytes) {
  let c = 0xffffffff;
  for (const b of bytes) c = CRC_TABLE[(c ^ b) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

function header(w, sec, nanosec, frameId) {
  w.int32(sec).uint32(nanosec).string(frameId);
}

function imuMessage(kind, i, sec, nanosec) {
  const w = new CdrWriter({ kind });
  header(w, sec, nanosec, "imu_link");
  const q = [0, 0, Math.sin(i * 0.01) * 0.5, Math.cos(i * 0.01)];
  q.forEach((v) => w.float64(v));
  const cov = (base) => Array.from({ length: 9 }, (_, k) => base + k * 0.001);
  w.float64Array(cov(-1), false);
  const gyro = [Math.sin(i * 0.1), Math.cos(i * 0.1), 0.01 * i];
  gyro.forEach((v) => w.float64(v));
  w.float64Array(cov(0.1), false);
  const accel = [i * 0.125, -i * 0.5, 9.80665 + Math.sin(i * 0.3) * 1e-3];
  accel.forEach((v) => w.float64(v));
  w.float64Array(cov(0.2), false);
  return { data: w.data, expected: ["imu", sec, nanosec, ...gyro, ...accel] };
}

const JOINTS = ["FL", "FR", "RL", "RR"].flatMap((leg) =>
  ["hip", "thigh", "calf"].map((part) => `${leg}_${part}_joint`));

function jointMessage(kind, j, sec, nanosec) {
  const w = new CdrWriter({ kind });
  header(w, sec, nanosec, "");
  w.sequenceLength(JOINTS.length);
  JOINTS.forEach((name) => w.string(name));
  w.float64Array(JOINTS.map((_, k) => 0.1 * k + j * 0.01), true);  // position
  w.float64Array([], true);  // velocity: empty, so no alignment padding before effort's count
  // Every tenth message publishes no effort.
  const effort = j % 10 === 9 ? [] : JOINTS.map((_, k) => (k - 6) * 1.5 + Math.sin(j + k) * 3);
  w.float64Array(effort, true);
  return {
    data: w.data,
    expected: ["joints", sec, nanosec, JOINTS.length, ...JOINTS, effort.length, ...effort],
  };
}

const ENCODINGS = ["rgb8", "bgr8", "mono8", "rgba8", "bgra8"];
const WIDTH = 7;
const HEIGHT = 5;

function imageMessage(kind, k, sec, nanosec, encoding) {
  const channels = { rgb8: 3, bgr8: 3, mono8: 1, rgba8: 4, bgra8: 4, "16UC1": 2 }[encoding];
  const step = WIDTH * channels + (k % 2 === 1 ? 3 : 0);  // odd frames pad each row
  const data = new Uint8Array(step * HEIGHT).fill(0xee);
  for (let y = 0; y < HEIGHT; ++y) {
    for (let x = 0; x < WIDTH; ++x) {
      const [r, g, b] = pixel(k, x, y);
      const px = {
        rgb8: [r, g, b], bgr8: [b, g, r], mono8: [gray(k, x, y)], rgba8: [r, g, b, 200],
        bgra8: [b, g, r, 100], "16UC1": [x, y],
      }[encoding];
      data.set(px, y * step + x * channels);
    }
  }
  const w = new CdrWriter({ kind });
  header(w, sec, nanosec, "camera_optical_frame");
  w.uint32(HEIGHT).uint32(WIDTH).string(encoding).uint8(0).uint32(step);
  w.uint8Array(data, true);
  return { data: w.data, expected: ["image", sec, nanosec, k, encoding, WIDTH, HEIGHT] };
}

function pngMessage(kind, k, sec, nanosec) {
  const png = new pngjs.PNG({ width: 9, height: 4 });
  for (let y = 0; y < png.height; ++y) {
    for (let x = 0; x < png.width; ++x) {
      png.data.set([...pixel(k, x, y), 255], (y * png.width + x) * 4);
    }
  }
  const bytes = pngjs.PNG.sync.write(png, { colorType: 2 });
  const w = new CdrWriter({ kind });
  header(w, sec, nanosec, "camera_optical_frame");
  w.string("rgb8; png compressed bgr8");
  w.uint8Array(bytes, true);
  return { data: w.data, expected: ["png", sec, nanosec, k, png.width, png.height] };
}

// The gait the controller runs: x = step height, y = hip splay (m), as crossgait reads it.
function gaitMessage(kind, g, sec, nanosec) {
  const w = new CdrWriter({ kind });
  header(w, sec, nanosec, "base_link");
  const v = [0.03 + 0.09 * (g % 4), 0.05 + 0.04 * (g % 3), 0];
  v.forEach((x) => w.float64(x));
  return { data: w.data, expected: ["gait", sec, nanosec, v[0], v[1]] };
}

function stringMessage(kind, text) {
  const w = new CdrWriter({ kind });
  w.string(text);
  return { data: w.data, expected: undefined };
}

// Collects the file in memory; position() is what the writer records in its indexes.
class MemoryWritable {
  constructor(opts) {
    this.parts = [];
    this.length = 0;
    this.opts = opts;
    this.dataEndOffset = undefined;
  }
  position() {
    return BigInt(this.length);
  }
  async write(buffer) {
    const bytes = new Uint8Array(buffer);  // copy: the writer reuses its buffer
    const atStart = this.length === 0;
    if (bytes.length === 13 && bytes[0] === 0x0f) this.dataEndOffset = this.length;
    this.push(bytes);
    if (atStart && this.opts.unknownRecord) {
      // A record with an opcode the spec does not define: readers must skip it.
      const content = new TextEncoder().encode("crossgait: opcode 0x80 is unknown");
      const record = new Uint8Array(9 + content.length);
      const view = new DataView(record.buffer);
      view.setUint8(0, 0x80);
      view.setBigUint64(1, BigInt(content.length), true);
      record.set(content, 9);
      this.push(record);
    }
  }
  push(bytes) {
    this.parts.push(bytes);
    this.length += bytes.length;
  }
  bytes() {
    const out = new Uint8Array(this.length);
    let offset = 0;
    for (const part of this.parts) {
      out.set(part, offset);
      offset += part.length;
    }
    return out;
  }
}

function compressor(compression) {
  if (compression === "zstd") {
    return (data) => ({ compression: "zstd", compressedData: zstd.compress(data, 3) });
  }
  if (compression === "lz4") {
    return (data) => ({ compression: "lz4", compressedData: lz4.compress(data) });
  }
  return undefined;  // the writer stores chunks uncompressed (compression "")
}

async function main() {
  const opts = parseArgs(process.argv.slice(2));
  await zstd.isLoaded;
  const kind = opts.bigEndian ? EncapsulationKind.CDR_BE : EncapsulationKind.CDR_LE;
  const writable = new MemoryWritable(opts);
  const writer = new McapWriter({
    writable,
    useChunks: opts.chunked,
    chunkSize: opts.chunkSize,
    compressChunk: compressor(opts.compression),
    useStatistics: opts.summary && opts.statistics,
    useSummaryOffsets: opts.summary,
    repeatSchemas: opts.summary,
    repeatChannels: opts.summary,
    useAttachmentIndex: opts.summary,
    useMetadataIndex: opts.summary,
    useChunkIndex: opts.summary,
    useMessageIndex: true,
  });
  await writer.start({ profile: "ros2", library: "crossgait write_mcap.mjs" });

  const header = ["builtin_interfaces/Time", "std_msgs/Header"];
  const vec = ["geometry_msgs/Quaternion", "geometry_msgs/Vector3"];
  const schema = async (name, type, deps) =>
    writer.registerSchema({ name, encoding: "ros2msg", data: schemaText(type, deps) });
  const schemas = {
    imu: await schema("sensor_msgs/msg/Imu", "sensor_msgs/Imu", [...header, ...vec]),
    joints: await schema("sensor_msgs/msg/JointState", "sensor_msgs/JointState", header),
    image: await schema("sensor_msgs/msg/Image", "sensor_msgs/Image", header),
    png: await schema("sensor_msgs/msg/CompressedImage", "sensor_msgs/CompressedImage", header),
    gait: await schema("geometry_msgs/msg/Vector3Stamped", "geometry_msgs/Vector3Stamped",
      [...header, "geometry_msgs/Vector3"]),
    string: await writer.registerSchema({
      name: "std_msgs/msg/String",
      encoding: "ros2msg",
      data: new TextEncoder().encode("string data\n"),
    }),
  };
  const qos = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n";
  const channel = async (topic, schemaId) => writer.registerChannel({
    topic, schemaId, messageEncoding: "cdr", metadata: new Map([["offered_qos_profiles", qos]]),
  });
  const channels = {
    imu: await channel("/imu", schemas.imu),
    joints: await channel("/joint_states", schemas.joints),
    image: await channel("/camera/image_raw", schemas.image),
    png: await channel("/camera/image_raw/compressed", schemas.png),
    depth: await channel("/camera/depth/image_raw", schemas.image),
    chatter: await channel("/chatter", schemas.string),
    gait: await channel("/gait_parameters", schemas.gait),
  };

  // @mcap/core 2.2.2 records a wrong metadata/attachment index offset when these follow
  // unchunked messages, so they come first.
  await writer.addMetadata({
    name: "rosbag2",
    metadata: new Map([["serialized_metadata", "rosbag2_bagfile_information: {}"]]),
  });
  await writer.addAttachment({
    logTime: 1n, createTime: 2n, name: "calibration.yaml", mediaType: "application/yaml",
    data: new TextEncoder().encode("camera_matrix: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n"),
  });

  const nImu = opts.small ? 24 : 200;
  const base = 1_700_000_000n * 1_000_000_000n;
  const messages = [];  // { logTime, channelId, data, expected }
  const add = (logTime, channelId, msg) => messages.push({ logTime, channelId, ...msg });
  const split = (ns) => [Number(ns / 1_000_000_000n), Number(ns % 1_000_000_000n)];
  for (let i = 0; i < nImu; ++i) {  // 200 Hz
    const t = base + BigInt(i) * 5_000_000n + 123n;
    add(t, channels.imu, imuMessage(kind, i, ...split(t)));
  }
  for (let j = 0; j < nImu / 2; ++j) {  // 100 Hz, stamped in simulation time from 10 s
    const t = base + BigInt(j) * 10_000_000n + 1_000n;
    const stamp = 10_000_000_000n + BigInt(j) * 10_000_001n;
    add(t, channels.joints, jointMessage(kind, j, ...split(stamp)));
  }
  for (let k = 0; k < nImu / 20; ++k) {  // 10 Hz
    const t = base + BigInt(k) * 100_000_000n + 456n;
    add(t, channels.image, imageMessage(kind, k, ...split(t), ENCODINGS[k % ENCODINGS.length]));
    if (k % 2 === 0) {
      const tc = t + 2_000_000n;
      add(tc, channels.png, pngMessage(kind, k / 2, ...split(tc)));
    }
  }
  for (let g = 0; g < nImu / 40; ++g) {  // 5 Hz
    const t = base + BigInt(g) * 200_000_000n + 321n;
    add(t, channels.gait, gaitMessage(kind, g, ...split(t)));
  }
  for (let k = 0; k < 2; ++k) {
    const t = base + BigInt(k) * 300_000_000n + 789n;
    const depth = imageMessage(kind, k, ...split(t), "16UC1");
    add(t, channels.depth, { ...depth, expected: undefined });  // read only to see it refused
    add(t + 1n, channels.chatter, stringMessage(kind, `hello ${k}`));
  }
  messages.sort((a, b) => (a.logTime < b.logTime ? -1 : a.logTime > b.logTime ? 1 : 0));

  const lines = [];
  let sequence = 0;
  for (const m of messages) {
    await writer.addMessage({
      channelId: m.channelId, sequence: sequence++, logTime: m.logTime, publishTime: m.logTime,
      data: m.data,
    });
    if (m.expected !== undefined) lines.push(m.expected.map(String).join(" "));
  }
  await writer.end();

  const file = writable.bytes();
  if (opts.unknownRecord) {
    // The writer's data-section CRC does not cover the injected record: recompute it.
    const at = writable.dataEndOffset;
    new DataView(file.buffer).setUint32(at + 9, crc32(file.subarray(0, at)), true);
  }
  writeFileSync(opts.out, file);
  writeFileSync(`${opts.out}.expected.txt`, lines.join("\n") + "\n");
}

await main();
