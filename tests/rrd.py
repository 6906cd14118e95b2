"""Reading Rerun recordings back for the tests (``rerun.chunk.RrdReader``, pyarrow only)."""
import numpy as np
from rerun.chunk import RrdReader


def read(path):
    """{entity path: {"static": {column: values}, "rows": {column: values sorted by step}}}."""
    found = {}
    for chunk in RrdReader(path).stream().collect().stream():
        entry = found.setdefault(chunk.entity_path, {"static": {}, "rows": {}})
        data = chunk.to_record_batch().to_pydict()
        data.pop("rerun.controls.RowId")
        if chunk.is_static:
            entry["static"].update(data)
        else:
            for key, values in data.items():
                entry["rows"].setdefault(key, []).extend(values)
    for entry in found.values():
        rows = entry["rows"]
        if "step" in rows:
            order = np.argsort(rows["step"], kind="stable")
            entry["rows"] = {k: [v[i] for i in order] for k, v in rows.items()}
    return found


def scalars(found, path):
    return np.array(found[path]["rows"]["Scalars:scalars"], dtype=float)


def bars(found, path):
    return np.array([cell[0]["buffer"] for cell in found[path]["rows"]["BarChart:values"]])
