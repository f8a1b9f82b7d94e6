# The FEniCSx environment as a Docker image, for hosts with a Docker engine
# (docker/provision builds it as ehd-shape-env:HASH; docker/run uses it).
#
# Same recipe as the root filesystem that docker/provision makes with
# debootstrap on hosts without Docker: Debian 13 plus exactly the packages of
# docker/packages.txt, installed by the same script, docker/install-packages,
# which also checks that BLAS/LAPACK resolve to OpenBLAS. The apt sources
# are the base image's own.
#
# `make image` (docker/build-image) builds the stage `test`, which runs the
# test suite in a RUN step, then the final image. BASE is the Debian 13
# base: Docker Hub's by default; docker/build-image gives podman a local
# debootstrap minbase instead.
ARG BASE=debian:trixie-slim
FROM ${BASE} AS env

# Open MPI 5 as root over shared memory (docker/in-env sets the same, and
# also PYTHONPATH, HOME, MPLCONFIGDIR and an Xvfb display for pyvista).
# The settings come first, so that the checkout's COPY is the only step
# after the 3 GB package layer (podman's vfs storage copies the whole file
# system for each step).
ENV OMPI_ALLOW_RUN_AS_ROOT=1 \
    OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    OMPI_MCA_btl=self,sm \
    OMPI_MCA_pml=ob1 \
    PRTE_MCA_rmaps_default_mapping_policy=:oversubscribe
WORKDIR /opt/ehd-shape
ENTRYPOINT ["/opt/ehd-shape/docker/in-env"]
# The default job is the validation (docker/run inside the image runs commands
# natively); `docker run IMAGE make test` runs the tests instead.
CMD ["python3", "-m", "ehd3d", "validate", "--out", "validation"]

COPY docker/packages.txt docker/install-packages /tmp/ehd-provision/
RUN /tmp/ehd-provision/install-packages /tmp/ehd-provision/packages.txt \
    && rm -rf /tmp/ehd-provision

COPY . /opt/ehd-shape

# The test suite inside the image: every test in the environment, then the
# MPI-marked ones on 2 ranks (make test's steps but the host venv's, which
# needs PyPI and tests a host). Not part of the final image.
FROM env AS test
RUN make test-env test-mpi

FROM env
