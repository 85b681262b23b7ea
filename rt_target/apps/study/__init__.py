"""`rt-target study`: the thesis's chapter 5 reproduced from our own runs, beside its
figures, and the noise-robust identification and adaptive DMDc that go past it."""
