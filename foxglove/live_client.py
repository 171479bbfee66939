"""A Foxglove WebSocket client that subscribes to every channel a `caging run --live` server
advertises and counts what it receives, as a viewer would load the server: used to measure the
live view's effect on a run (BENCHMARKS.md, "Live view").

Usage: python3 foxglove/live_client.py PORT [SECONDS]
Connects to ws://127.0.0.1:PORT (retrying while the run starts), stays until the server closes
or SECONDS pass, then prints a JSON summary: channels, messages and bytes received.
Needs the `websockets` package.
"""

import asyncio
import json
import sys
import time

import websockets

SUBPROTOCOL = "foxglove.sdk.v1"


async def connect(url, deadline):
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.05)


async def main(port, seconds):
    deadline = time.monotonic() + seconds
    socket = await connect(f"ws://127.0.0.1:{port}", deadline)
    channels, messages, received = {}, 0, 0
    subscription = 0
    try:
        while time.monotonic() < deadline:
            try:
                frame = await asyncio.wait_for(socket.recv(), deadline - time.monotonic())
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, str):
                message = json.loads(frame)
                if message.get("op") == "advertise":
                    new = []
                    for channel in message["channels"]:
                        subscription += 1
                        channels[channel["id"]] = channel["topic"]
                        new.append({"id": subscription, "channelId": channel["id"]})
                    await socket.send(json.dumps({"op": "subscribe", "subscriptions": new}))
            elif frame and frame[0] == 1:  # message data
                messages += 1
                received += len(frame)
    finally:
        await socket.close()
    print(json.dumps({"channels": len(channels), "messages": messages, "bytes": received}))


if __name__ == "__main__":
    asyncio.run(main(int(sys.argv[1]), float(sys.argv[2]) if len(sys.argv) > 2 else 600.0))
