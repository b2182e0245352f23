import json
import subprocess
import sys


def test_import_loaders_does_not_import_the_pipeline(dataset_dir):
    code = (
        "import sys, json\n"
        "import truebox.loaders as L\n"
        f"ds = L.FrameStream({str(dataset_dir[0])!r}, 'train')\n"
        "n = sum(1 for _ in ds)\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('cv2', 'av', 'onnxruntime', 'pandas')\n"
        "       or m.startswith('truebox.generator')]\n"
        "print(json.dumps({'n': n, 'bad': bad}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["n"] == len(dataset_dir[1])
    assert result["bad"] == []
