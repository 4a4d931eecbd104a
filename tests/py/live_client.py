"""A Foxglove WebSocket protocol client for tests/mcap.rs (subprotocol foxglove.sdk.v1, the
foxglove crate's name for the protocol that was foxglove.websocket.v1; both are offered):
connects to ws://ADDR, waits for the server's `advertise`, subscribes to TOPIC and
prints, as JSON, the log times (ns) of the first N `messageData` frames it receives, or
an error after TIMEOUT seconds. Binary messageData frame: opcode 0x01, u32 subscription
id, u64 log time, payload (little-endian)."""
import asyncio
import json
import struct
import sys

import websockets


async def run(addr, topic, n, timeout):
    deadline = asyncio.get_running_loop().time() + timeout
    last_err = None
    while True:
        try:
            ws = await websockets.connect(f"ws://{addr}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                          max_size=None, open_timeout=2)
            break
        except Exception as e:  # the server may not listen yet
            last_err = e
            if asyncio.get_running_loop().time() > deadline:
                return {"error": f"cannot connect: {last_err}"}
            await asyncio.sleep(0.1)
    times = []
    server_info = None
    async with ws:
        subscribed = False
        while len(times) < n:
            left = deadline - asyncio.get_running_loop().time()
            if left <= 0:
                return {"error": "timeout", "times": times, "subscribed": subscribed}
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except asyncio.TimeoutError:
                return {"error": "timeout", "times": times, "subscribed": subscribed}
            if isinstance(frame, str):
                m = json.loads(frame)
                if m.get("op") == "serverInfo":
                    server_info = m.get("name")
                if m.get("op") == "advertise" and not subscribed:
                    for c in m["channels"]:
                        if c["topic"] == topic:
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": 1, "channelId": c["id"]}]}))
                            subscribed = True
            elif frame[0] == 0x01:
                sub, t = struct.unpack_from("<IQ", frame, 1)
                if sub == 1:
                    times.append(t)
    return {"times": times, "server": server_info}


if __name__ == "__main__":
    addr, topic, n, timeout = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    print(json.dumps(asyncio.run(run(addr, topic, n, timeout))))
