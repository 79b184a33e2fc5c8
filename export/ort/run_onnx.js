#!/usr/bin/env node
// Runs an ONNX model on ONNX Runtime (npm's onnxruntime-node, CPU), for liftkit's export
// parity tests and `liftkit bench export`.
//   node run_onnx.js run JOB.json    each case: read `input` (raw float32, little-endian,
//                                    shape `dims`), run, write `output` (raw float32) and
//                                    print {"outputs": [{"output", "dims"}]} on stdout
//   node run_onnx.js bench JOB.json  each case: `warmup` untimed runs, then `repeats` timed
//                                    ones; prints {"cases": [{"dims", "ms": [...]}]}
// JOB.json: {"model": PATH, "threads": N, "input_name": "keypoints_2d", "output_name": (default
// the first output), "cases": [...]}
'use strict';
const fs = require('fs');
const path = require('path');

function fail(message) {
  process.stderr.write(`run_onnx.js: ${message}\n`);
  process.exit(1);
}

let ort;
try {
  ort = require(path.join(__dirname, 'node_modules', 'onnxruntime-node'));
} catch (e) {
  fail(`onnxruntime-node is not installed in ${__dirname} (run .ci/install): ${e.message}`);
}

function readInput(file, dims) {
  const buf = fs.readFileSync(file);
  const count = dims.reduce((a, b) => a * b, 1);
  if (buf.length !== count * 4) fail(`${file}: ${buf.length} bytes, expected ${count * 4} for dims [${dims}]`);
  const data = new Float32Array(count);
  for (let i = 0; i < count; i++) data[i] = buf.readFloatLE(i * 4);
  return new ort.Tensor('float32', data, dims);
}

async function main() {
  const [mode, jobFile] = process.argv.slice(2);
  if (!['run', 'bench'].includes(mode) || !jobFile) fail('usage: run_onnx.js run|bench JOB.json');
  const job = JSON.parse(fs.readFileSync(jobFile, 'utf8'));
  const session = await ort.InferenceSession.create(job.model, {
    intraOpNumThreads: job.threads || 1,
    interOpNumThreads: 1,
    executionMode: 'sequential',
    graphOptimizationLevel: 'all',
  });
  const inputName = job.input_name || session.inputNames[0];
  const outputName = job.output_name || session.outputNames[0];
  if (!session.outputNames.includes(outputName))
    fail(`${job.model} has no output '${outputName}' (it has ${session.outputNames.join(', ')})`);
  const results = [];
  for (const c of job.cases) {
    const feeds = {[inputName]: readInput(c.input, c.dims)};
    if (mode === 'run') {
      const out = (await session.run(feeds))[outputName];
      const bytes = Buffer.alloc(out.data.length * 4);
      for (let i = 0; i < out.data.length; i++) bytes.writeFloatLE(out.data[i], i * 4);
      fs.writeFileSync(c.output, bytes);
      results.push({output: c.output, dims: out.dims.map(Number)});
    } else {
      for (let i = 0; i < (c.warmup || 1); i++) await session.run(feeds);
      const ms = [];
      for (let i = 0; i < (c.repeats || 5); i++) {
        const t0 = process.hrtime.bigint();
        await session.run(feeds);
        ms.push(Number(process.hrtime.bigint() - t0) / 1e6);
      }
      results.push({dims: c.dims, ms});
    }
  }
  process.stdout.write(JSON.stringify(mode === 'run' ? {outputs: results} : {cases: results}) + '\n');
}

main().catch((e) => fail(e.message || String(e)));
