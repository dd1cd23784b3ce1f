#!/usr/bin/env python3
"""Writes os_system.tar: a torch.save-style zip whose data.pkl calls os.system('touch
/tmp/psmnet_cli_pwned') when unpickled by an unrestricted loader. psmnet-cl must refuse the global
before calling anything; the CLI test checks the marker file never appears."""
import struct, sys, zipfile

def unicode(s):
    b = s.encode()
    return b"X" + struct.pack("<I", len(b)) + b

cmd = "touch /tmp/psmnet_cli_pwned"
pkl = b"\x80\x02" + b"cos\nsystem\n" + unicode(cmd) + b"\x85" + b"R" + b"."
path = sys.argv[1] if len(sys.argv) > 1 else "os_system.tar"
with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as z:
    z.writestr("archive/data.pkl", pkl)
    z.writestr("archive/version", "3\n")
