// A static file server for the example (dms-server serves only its own viewer): serves the
// repository's web/ folder, so the page (three/example/), three from npm
// (three/node_modules/three/) and the decoder the server's viewer uses (viewer/dms.js,
// viewer/dms.wasm) share one origin. The .dms stream comes from dms-server (CORS: any origin).
//   node example/serve.mjs [--port 8081] [--host 127.0.0.1]    (port 0: any free port)
// Prints the example's URL. No dependencies.

import { createServer } from 'node:http';
import { readFile, stat } from 'node:fs/promises';
import { extname, join, normalize, resolve, sep, dirname } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = resolve(dirname(fileURLToPath(import.meta.url)), '../..');
const arg = (name, dflt) => {
  const i = process.argv.indexOf(`--${name}`);
  return i > 0 ? process.argv[i + 1] : dflt;
};
const types = {
  '.html': 'text/html; charset=utf-8', '.js': 'text/javascript; charset=utf-8', '.mjs': 'text/javascript; charset=utf-8',
  '.wasm': 'application/wasm', '.json': 'application/json', '.css': 'text/css', '.png': 'image/png',
};

const server = createServer(async (req, res) => {
  let path = decodeURIComponent(new URL(req.url, 'http://x').pathname);
  if (path.endsWith('/')) path += 'index.html';
  const file = normalize(join(root, path));
  try {
    if (!file.startsWith(root + sep) || !(await stat(file)).isFile()) throw new Error('not a file');
    const body = await readFile(file);
    res.writeHead(200, { 'Content-Type': types[extname(file)] || 'application/octet-stream', 'Cache-Control': 'no-cache' });
    res.end(req.method === 'HEAD' ? undefined : body);
  } catch {
    res.writeHead(404, { 'Content-Type': 'text/plain' });
    res.end(`${path}: not found\n`);
  }
});
server.listen(Number(arg('port', 8081)), arg('host', '127.0.0.1'), () => {
  const { address, port } = server.address();
  console.log(`http://${address}:${port}/three/example/`);
});
