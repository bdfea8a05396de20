"""Build the installable add-on zip: ``python plugins/blender/build_zip.py [OUT.zip]``
(default: dist/luiviton_blender.zip). Blender: Edit > Preferences > Add-ons > Install from Disk."""
from __future__ import annotations

import os
import sys
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
PKG = "luiviton_blender"


def build(out: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name in sorted(os.listdir(os.path.join(HERE, PKG))):
            if name.endswith(".py"):
                # fixed timestamps: the same sources give the same bytes
                info = zipfile.ZipInfo(f"{PKG}/{name}", date_time=(2026, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                with open(os.path.join(HERE, PKG, name), "rb") as f:
                    z.writestr(info, f.read())
    return out


if __name__ == "__main__":
    print(build(sys.argv[1] if len(sys.argv) > 1 else os.path.join("dist", f"{PKG}.zip")))
