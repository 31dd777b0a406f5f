#!/usr/bin/env bash
# The scene-XML worked example (scenes/README.md): generate a small capture, export it as a
# Mitsuba scene, refine from the XML and from the capture folder; both print the same
# psnr_init. Usage: bash scenes/xml_example.sh [OUT]   (default out/xml_example)
set -euo pipefail
out="${1:-out/xml_example}"
mitremesh make-scene band "$out/band" --views 12 --res 64
mitremesh export-scene --capture "$out/band" --mesh "$out/band/init.ply" --out "$out/xml/scene.xml"
mitremesh refine --scene "$out/xml/scene.xml" --out "$out/xml_run" --iterations 50 --quiet
mitremesh refine --capture "$out/band" --mesh "$out/band/init.ply" --out "$out/capture_run" \
    --iterations 50 --quiet
