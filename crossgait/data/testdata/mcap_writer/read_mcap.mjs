#!/usr/bin/env node
// Reads an MCAP file with @mcap/core, the independent check of crossgait's MCAP writer
// (mcap_writer_test.cpp): first through McapIndexedReader (summary, chunk indexes and message
// indexes, as tools that seek read it), then front to back through McapStreamReader (every
// record's framing). Prints what it found, one fact per line, for the C++ test to compare:
//
//   header PROFILE LIBRARY / schema NAME ENCODING / channel TOPIC SCHEMA ENCODING QOS_LINES
//   statistics MESSAGES CHUNKS / chunk COMPRESSION / message TOPIC LOG_NS FIELDS... / stream RECORDS
//
//   node read_mcap.mjs FILE.mcap
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { CdrReader } from "@foxglove/cdr";
import zstd from "@foxglove/wasm-zstd";
import { open, readFile } from "node:fs/promises";

await zstd.isLoaded;
const decompressHandlers = { zstd: (buffer, size) => zstd.decompress(buffer, Number(size)) };
const file = process.argv[2];
const fh = await open(file, "r");
const size = (await fh.stat()).size;
const readable = {
  size: async () => BigInt(size),
  read: async (offset, length) => {
    const b = Buffer.alloc(Number(length));
    await fh.read(b, 0, Number(length), Number(offset));
    return new Uint8Array(b.buffer, b.byteOffset, b.length);
  },
};
const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
const out = [];
out.push(`header ${reader.header.profile} ${reader.header.library}`);
for (const s of reader.schemasById.values()) out.push(`schema ${s.name} ${s.encoding} ${s.data.length}`);
for (const c of reader.channelsById.values()) {
  const schema = reader.schemasById.get(c.schemaId);
  const qos = c.metadata.get("offered_qos_profiles") ?? "";
  out.push(`channel ${c.topic} ${schema.name} ${c.messageEncoding} ${qos.split("\n").length}`);
}
out.push(`statistics ${reader.statistics.messageCount} ${reader.statistics.chunkCount}`);
for (const ci of reader.chunkIndexes) out.push(`chunk ${ci.compression}`);

const header = (r) => {
  const sec = r.int32(), nanosec = r.uint32();
  r.string();  // frame_id
  return `${sec}.${String(nanosec).padStart(9, "0")}`;
};
for await (const m of reader.readMessages()) {
  const channel = reader.channelsById.get(m.channelId);
  const type = reader.schemasById.get(channel.schemaId).name;
  const r = new CdrReader(m.data);
  const fields = [header(r)];
  if (type === "sensor_msgs/msg/Imu") {
    r.float64Array(4); r.float64Array(9);
    fields.push(...r.float64Array(3)); r.float64Array(9);
    fields.push(...r.float64Array(3)); r.float64Array(9);
  } else if (type === "sensor_msgs/msg/JointState") {
    const names = r.stringArray(r.sequenceLength());
    r.float64Array(r.sequenceLength()); r.float64Array(r.sequenceLength());
    fields.push(names.join("|"), ...r.float64Array(r.sequenceLength()));
  } else if (type === "sensor_msgs/msg/Image") {
    const height = r.uint32(), width = r.uint32(), encoding = r.string();
    r.uint8();
    const step = r.uint32();
    const data = r.uint8Array(r.sequenceLength());
    let sum = 0;
    for (const v of data) sum += v;
    fields.push(height, width, encoding, step, data.length, sum);
  } else if (type === "sensor_msgs/msg/CompressedImage") {
    const format = r.string();
    const data = r.uint8Array(r.sequenceLength());
    fields.push(JSON.stringify(format), data.length, data[1] === 0x50 && data[2] === 0x4e && data[3] === 0x47 ? "png" : "not-png");
  } else if (type === "geometry_msgs/msg/Vector3Stamped") {
    fields.push(r.float64(), r.float64(), r.float64());
  }
  out.push(`message ${channel.topic} ${m.logTime} ${fields.join(" ")}`);
}
await fh.close();

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(new Uint8Array(await readFile(file)));
let records = 0, done = false;
for (let r; (r = stream.nextRecord()); ) {
  ++records;
  if (r.type === "Footer") done = true;
}
if (!stream.done() || !done) throw new Error("the stream reader did not reach the footer and the closing magic");
out.push(`stream ${records}`);
console.log(out.join("\n"));
