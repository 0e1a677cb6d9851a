"""A TCP proxy that holds each piece of a client's request DELAY seconds before forwarding it:
an object store a round trip away, for scripts/bench-scale.sh (no netem on these machines).
    python3 scripts/slow-proxy.py LISTEN_PORT TARGET_PORT DELAY"""
import asyncio, sys
listen, target, delay = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
async def pipe(r, w, wait):
    try:
        while data := await r.read(65536):
            if wait:
                await asyncio.sleep(delay)
            w.write(data)
            await w.drain()
    finally:
        w.close()
async def handle(cr, cw):
    sr, sw = await asyncio.open_connection("127.0.0.1", target)
    await asyncio.gather(pipe(cr, sw, True), pipe(sr, cw, False))
async def main():
    server = await asyncio.start_server(handle, "127.0.0.1", listen)
    async with server:
        await server.serve_forever()
asyncio.run(main())
