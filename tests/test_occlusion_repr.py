import numpy as np

import occluders as occ


def test_repr_shows_kind_degree_shape_and_dtype_not_arrays():
    image = np.full((400, 300, 3), 200, np.uint8)
    res = occ.Circles()(image, bbox=(10, 20, 210, 320), degree=0.3, rng=0)
    text = repr(res)
    assert text.startswith("Occlusion(kind='circles', degree=0.3")
    assert "requested=0.3000" in text and "box=(10, 20, 210, 320)" in text
    assert "image=<uint8 (400, 300, 3)>" in text
    assert f"mask=<bool (400, 300), {int(res.mask.sum())} occluded>" in text
    assert "array" not in text and "[" not in text and len(text) < 200
