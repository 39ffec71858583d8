"""A Cyclone DDS peer for the motion-switcher interop test (CYCLONEDDS_URI pins it to the
loopback interface, no multicast).

argv: domain id, role.
* role "service": the robot's side. stdin: JSON {"active": name, "requests": N}. Answers
  CheckMode (data {"form": "0", "name": active}), ReleaseMode (active becomes "") and SelectMode
  until N distinct requests (by id) came or 20 s passed, then prints {"requests": [...]} (every
  field of each distinct request, in order).
* role "client": unitree_sdk2's side. Calls CheckMode, ReleaseMode, CheckMode on the service
  under test (each written again every 200 ms until answered, 10 s at most) and prints
  {"responses": [...]} (every field received).
A first line {"ready": true} says the entities exist."""

import json
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import unitree_api_idl as api

REQUEST = "rt/api/motion_switcher/request"
RESPONSE = "rt/api/motion_switcher/response"
CHECK, SELECT, RELEASE = 1001, 1002, 1003
WRITER_QOS = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))
READER_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(10))


def response(request, code, data):
    identity = api.RequestIdentity_(id=request.header.identity.id,
                                    api_id=request.header.identity.api_id)
    header = api.ResponseHeader_(identity=identity, status=api.ResponseStatus_(code=code))
    return api.Response_(header=header, data=data, binary=[])


def serve(dp, spec):
    reader = DataReader(dp, Topic(dp, REQUEST, api.Request_), qos=READER_QOS)
    writer = DataWriter(dp, Topic(dp, RESPONSE, api.Response_), qos=WRITER_QOS)
    print(json.dumps({"ready": True}), flush=True)
    active, seen, ids = spec["active"], [], set()
    deadline = time.monotonic() + 20.0
    while len(seen) < spec["requests"] and time.monotonic() < deadline:
        for r in reader.take(N=16):
            h = r.header
            if h.identity.id not in ids:
                ids.add(h.identity.id)
                seen.append({"id": h.identity.id, "api_id": h.identity.api_id,
                             "lease_id": h.lease.id,
                             "priority": h.policy.priority, "noreply": h.policy.noreply,
                             "parameter": r.parameter, "binary": list(r.binary)})
            code, data = 0, ""
            if h.identity.api_id == CHECK:
                data = json.dumps({"form": "0", "name": active})
            elif h.identity.api_id == RELEASE:
                active = ""
            elif h.identity.api_id == SELECT:
                active = json.loads(r.parameter)["name"]
            else:
                code = 3102
            writer.write(response(r, code, data))
        time.sleep(0.002)
    time.sleep(0.5)
    print(json.dumps({"requests": seen}), flush=True)


def call(reader, writer, ident, api_id):
    header = api.RequestHeader_(identity=api.RequestIdentity_(id=ident, api_id=api_id),
                                lease=api.RequestLease_(id=0),
                                policy=api.RequestPolicy_(priority=0, noreply=False))
    request = api.Request_(header=header, parameter="", binary=[7, 8, 9])
    deadline, resend = time.monotonic() + 10.0, 0.0
    while time.monotonic() < deadline:
        if time.monotonic() >= resend:
            writer.write(request)
            resend = time.monotonic() + 0.2
        for r in reader.take(N=16):
            h = r.header
            if h.identity.id == ident and h.identity.api_id == api_id:
                return {"id": h.identity.id, "api_id": h.identity.api_id,
                        "code": h.status.code, "data": r.data, "binary": list(r.binary)}
        time.sleep(0.005)
    return None


def client(dp):
    reader = DataReader(dp, Topic(dp, RESPONSE, api.Response_), qos=READER_QOS)
    writer = DataWriter(dp, Topic(dp, REQUEST, api.Request_), qos=WRITER_QOS)
    print(json.dumps({"ready": True}), flush=True)
    calls = [(1 << 40) + 1, CHECK], [(1 << 40) + 2, RELEASE], [(1 << 40) + 3, CHECK]
    print(json.dumps({"responses": [call(reader, writer, i, a) for i, a in calls]}), flush=True)


def main():
    dp = DomainParticipant(int(sys.argv[1]))
    if sys.argv[2] == "service":
        serve(dp, json.load(sys.stdin))
    else:
        client(dp)


main()
