// A link of a given rate between the browser and a server, for the streaming bench: a TCP proxy
// on loopback that passes requests as they come and releases the server's bytes at `bps`, all
// connections sharing one budget (as they share a real link). It also logs what it released,
// when, so the bench can compare the bytes received with what the link could have carried.
//
// A connection whose reader does not keep up (the browser stops reading a response nobody
// consumes) holds its bytes back and the others use the link; the budget does not accumulate
// while nothing is waiting, so time the link stands idle is lost, as on a real one.

import net from 'node:net';

const TICK_MS = 2;
const QUEUE = 1 << 16; // bytes a connection holds before the server is paused

// Starts a proxy to `target` ("host:port") at `bps` bytes per second (0: as fast as it can).
// Resolves to { url, released: [[ms since the epoch, total bytes]], close() }.
export async function startLink(target, bps) {
  const [host, port] = target.split(':');
  const conns = new Set();
  const released = [];
  let total = 0;
  const record = (n) => {
    total += n;
    released.push([Date.now(), total]);
  };
  const server = net.createServer((client) => {
    client.setNoDelay(true);
    const up = net.connect(Number(port), host);
    up.setNoDelay(true);
    const c = { client, up, queue: [], queued: 0, blocked: false };
    conns.add(c);
    client.on('data', (d) => up.write(d));
    client.on('drain', () => { c.blocked = false; });
    up.on('data', (d) => {
      if (!bps) {
        record(d.length);
        client.write(d);
        return;
      }
      c.queue.push(d);
      c.queued += d.length;
      if (c.queued > QUEUE) up.pause();
    });
    const end = () => {
      conns.delete(c);
      client.destroy();
      up.destroy();
    };
    // The server's end waits for its bytes still queued to be released.
    const upEnd = () => { if (!c.queued) end(); else c.ending = true; };
    up.on('end', upEnd);
    up.on('close', upEnd);
    up.on('error', end);
    client.on('error', end);
    client.on('close', end);
  });
  let last = Date.now();
  const timer = bps ? setInterval(() => {
    const now = Date.now();
    let budget = (bps * (now - last)) / 1000;
    last = now;
    // Round robin, a slice at a time, over the connections with bytes waiting and a reader.
    for (let again = true; again && budget >= 1;) {
      again = false;
      const ready = [...conns].filter((c) => c.queued && !c.blocked);
      if (!ready.length) break;
      const share = Math.max(1, Math.floor(budget / ready.length));
      for (const c of ready) {
        let n = Math.min(share, c.queued, Math.floor(budget));
        if (n <= 0) continue;
        budget -= n;
        record(n);
        while (n > 0) {
          const head = c.queue[0];
          const take = Math.min(n, head.length);
          if (!c.client.write(head.subarray(0, take))) c.blocked = true;
          if (take === head.length) c.queue.shift(); else c.queue[0] = head.subarray(take);
          c.queued -= take;
          n -= take;
        }
        if (c.queued <= QUEUE) c.up.resume();
        if (!c.queued && c.ending) { c.client.end(); conns.delete(c); }
        if (c.queued && !c.blocked) again = true;
      }
    }
  }, TICK_MS) : null;
  await new Promise((ok) => server.listen(0, '127.0.0.1', ok));
  return {
    url: `http://127.0.0.1:${server.address().port}`,
    released,
    close() {
      if (timer) clearInterval(timer);
      for (const c of conns) { c.client.destroy(); c.up.destroy(); }
      server.close();
    },
  };
}
