// Runs the Khronos glTF validator over each GLB named on the command line (see
// validate_gltf.sh); exit code 1 when any has an error.
const fs = require('fs');
const validator = require('gltf-validator');

async function main() {
  let failed = false;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      maxIssues: 0,
    });
    const i = report.issues;
    console.log(`${file}: ${i.numErrors} errors, ${i.numWarnings} warnings, ${i.numInfos} infos, ${i.numHints} hints`);
    for (const m of i.messages) {
      if (m.severity === 0) console.log(`  error ${m.code}: ${m.message} (${m.pointer || ''})`);
      else if (m.severity === 1) console.log(`  warning ${m.code}: ${m.message} (${m.pointer || ''})`);
    }
    if (i.numErrors > 0) failed = true;
  }
  process.exit(failed ? 1 : 0);
}
main().catch((e) => { console.error(e); process.exit(2); });
