"""Run by Debian's /usr/bin/python3: every mesh URI of a URDF fetched through ROS 1's
resource_retriever (what rviz uses), with ROS_PACKAGE_PATH as the caller set it.

usage: resolve_meshes.py URDF   prints JSON {uri: sha256 of the bytes, or "error: ..."}
"""

import hashlib
import json
import re
import sys
from pathlib import Path

import resource_retriever


def main(urdf):
    out = {}
    for uri in sorted(set(re.findall(r'filename="([^"]+)"', Path(urdf).read_text()))):
        try:
            data = resource_retriever.get(uri)
            data = data if isinstance(data, bytes) else data.read()
            out[uri] = hashlib.sha256(data).hexdigest()
        except Exception as err:  # report each failure, keep going
            out[uri] = f"error: {err}"
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
