"""What ``vibscreen.kernel``'s Cython annotations mean where Cython is not installed (a
host's Python, which runs the kernel uncompiled): nothing. Types are the Python types
that hold the same values and the decorators leave their function or class as it is."""

compiled = False
double = float
long = int
bint = bool
Py_ssize_t = int
int = int
void = None


def declare(t=None, value=None, **kwds):
    return value


def cast(t, value):
    return t(value)


def _same(x):
    return x


cclass = cfunc = ccall = inline = final = _same


def _passes(*args, **kwds):
    return _same


locals = exceptval = boundscheck = wraparound = cdivision = _passes
