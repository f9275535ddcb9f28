"""The preset dictionary of the records' codec (store.RECORD_CODEC): the shape of a record, its numbers zeroed.

zlib starts each record with these bytes as if it had just read them, so the keys, measurement names, limit
texts and documentation a record shares with every other cost almost nothing. It is the skeleton of a
simulated ``quick`` record (numbers 0.0, ids and hashes empty), frozen: a record packed with it is read with
it, so it never changes; a better one is a new codec beside this one.
"""

import base64
import zlib

_PACKED = (
    "eNrtGltv2zb3rwh++Tasji35kibbHoZhAwp8G4a12IYFg0BLlM2VElWSSpwE/u8755C6OUrS2F26h7RAa5HnfuPh5XaUKZ0zOzoP"
    "RonKS2bMmCs50TxROp2Eo1fByCQbnrP4kmsjVAGQIQzqqohFimgEwrVgEr/evvlpin8cpmUWUDwgTI3duBQF94P/f/PzD2OYwWFg"
    "KkoOo7ejguX4Y/ShEsn7MQiQvEeIVobR9AT+EpMNixbLWpKS2Q3+nlwp/X6SM1FMvF6x1wtYmAnRPbEql4SkDDeAdTGS/JK7IWGB"
    "axqAea6YTkk8JSWMaLHe2NFfCLNhNZ7hMmvF3CiQHv5PmBQrTTbAz0xY/O9KC8vHK9aoJDKROCCiqkFeG5cisZXmJm70u8BZVsL8"
    "JU/j1TWpvHNm1haGKpvgWDSNluMwGkezd1F4Hi3Ow9OvptPzKVlLlRwEUrq2Fy/SBzCjRYsJgqYgE8L98t3bt6PaAI3l8SMu1BUO"
    "uPhxTmXGeQy/qkJYcnCuUl4HzPiH72fLqbOQzsHcvHXwjka3aArCY1uyOPy4EXlFvr5Fk2VCEpbSgheWyZjdIMGUX4rEx1roIw/B"
    "gB5ArSS5yYU/8TuZns+W89OQ+FIM7DOQnKVmgwFc6n0OUZeDkLYlPrF5Oekk2NiIfLxdneXFh200IdidD7GnMJwdxZA48oxrXiTO"
    "uqXSH4Hd4gCBxpG//TwOp9N3dTK3JWEaYj2IZvPFoIu9kz03EsNqVphaFk/oIzWryZByOcQeBE4OEUFp2tYVqkxJvAHbimId69yQ"
    "MpdMVjgPQvlgRTww+ZrKFsV2UUmJOQ5loIFUkEDKUa5zQ4qcQn20Db75FsECTyVVlGu//vQ2UFlgNzxAPv8zgRcm4ForHTBLc93y"
    "EKRXXMqgVAL1AQVbfdJr+PXfVuhqAwFN003y0a89TfY8k7NtTPjPrI1kes2NDZw4fVUeNv2REvuvjsg9cTsi7tmt5AnkjYw1iFGZ"
    "B5gfb6uOEGCflZDCXgc5WEwUdQjAWmdxseRJRUv218FaqZQiw+AkxjdQ8tnfqgFTMax6Iq1QlfwhPap3n9qGyPyTVYZjhPh06Xxw"
    "OFlYuPMYaju7foCzc9CnVj9RBdS9NU8PiOJj+DJiDapD22ifmTf0hK5TjBNWfi7e5hkZb6CtjoUGhbexS+Vny/OW9fXnY33zHKxp"
    "Q8E0y11jlXO7UWln1ULgIiYIDkGAULMz143lVMFhwOqKv7q7wNQS43bGcghbncwi6uq2s7MkZNmM0R5oeHjDZUoiGVVp6j47PO9B"
    "27nNgHW61Brg7+FNrFPcbWKbNpXpLX0PWcKwvJQcFLQ83tzglmE64BOGreTFBWlf/wN2fmwAR54JCb2+OlBKxEWj3gEcsSThbnfy"
    "HdE+QJchyujUVLB1oQwsvM63pd9MffDbtqEQ7RQtAAopaOtlowlagMlF4TbXuEdSEpD8zqVf7c+DjEnDu4SpErfj9yUANnz3zQGD"
    "VBCtospXXHfbrLKyrlHE5R2LQT0HW6SY9vTxQ1DdLsmN3/rmuQFpUwS+d6+a5jonvW5Hvx/uR8fxbpC09W0IYFeHUYw70LbRwwam"
    "1b4uDeAWXhjoLbtqiyKR3qMt2q5JXtO3Q7iYzXqGmIcRUqEdpvBhES7CuTvSouDaUXmixqtP7HaEfVhPWPQ9W5neWOH57nqMn4CM"
    "MtL5A9cxHk0R9vRgWRbR2cGihLPFGZXd8GD289fzI9ifLol9dIT20yPYv17s6A8CVdIKcEcdNcetOn1q//ra06wI/4nyvlfOw+ih"
    "SnlQnbunHL/Uv5f691L/Dqt/XEpRGiXSo2tfS+ml7j1SMDAtIROxkt0pg490mC9186VuvtTNz1w3KXClWBd4B+WOLfBENc47uXVd"
    "JLARrdwdld+3OigOpQOqLE/jTKs8biM1OlviFjjVIrNxWeatREjHyzOQQ73IcHfdh9tnebB9omW4cLZpr9A7R8+9u3SUrXKn3Krg"
    "7mYRa55pMrhzuObv3Z+Cs3dH/xRUf5//FJT+3f9TMHvvBJ6Ia1jG6SbrydZp7/Efw/rLPwpJBb0tmFwyPQHLdm9qJymzbNK8EJng"
    "c4MwoscG0SI8/XMcpYvT+dk8cvfEdVHunF/Wrzvc0MnfxtuifQKy23tS4c5O+tgD8ydFeTNAqRMcsbsR6VMamP8ISmgGw+19lE4S"
    "c/mYVkPCDAEMSUOLnsps7xY++CILIzY9na9Wy/nrr8CL9vpL159lnC7F8P2BWklOXKmfcjfzMVQ2rnnzFohJhh1HIjlzoxf+Vcsd"
    "XPKvP82GhdW/QfCvPfz7oB/f/DFuHw7Vc7W1HFd6tjJd3gNDFqcTdgCcdQCbZwyD5BbjcDEMdYdgDVo/d4K0yMQ67j9MOqQ9oYVg"
    "eLw9NvdcA8fVudflR7zi0KbzvWP2jCVW6eu9Q/b0LIqS6PXpv9ls7/yugDJYq7RK6mK2VjLldKiya77ijTAkaB0xFXWnTQStwV9t"
    "OElF+bTb/QOjLFVv"
)
#: The dictionary's bytes (its SHA-256 is pinned by tests/test_results_codec.py).
ZDICT = zlib.decompress(base64.b64decode("".join(_PACKED)))
