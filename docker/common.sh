# Shared by docker/provision and docker/run (sourced, not run).
#
# Which environment a command runs in, chosen in this order:
#   docker  a Docker engine answers (`docker info` succeeds): the image built
#           from docker/Dockerfile, tagged by the environment hash
#   native  the host is Debian 13 and has every package of packages.txt
#   chroot  a Debian 13 root filesystem made by docker/provision
# EHD_ENV=docker|native|chroot forces one.

ehd_docker_dir=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
ehd_project_dir=$(dirname "$ehd_docker_dir")
ehd_packages_file=$ehd_docker_dir/packages.txt

# Bump when the way the root filesystem is built changes in a way that
# packages.txt and install-packages do not show: it is part of the hash.
ehd_recipe_version=1
ehd_suite=trixie
ehd_cache_root=${EHD_ENV_CACHE:-/var/cache/ehd-shape}
ehd_marker=.ehd-env-complete

ehd_log() { printf '%s: %s\n' "${0##*/}" "$*" >&2; }

# ehd_die WHAT [HINT...]: say what failed and what to do, exit 1.
ehd_die() {
    printf '%s: error: %s\n' "${0##*/}" "$1" >&2
    shift
    local line
    for line in "$@"; do printf '  %s\n' "$line" >&2; done
    exit 1
}

# The package names of packages.txt (or of the list FILE), comments and
# blank lines dropped.
ehd_packages() {
    sed -e 's/#.*//' -e 's/[[:space:]]//g' "${1:-$ehd_packages_file}" | grep -v '^$'
}

ehd_arch() { dpkg --print-architecture 2>/dev/null || uname -m; }

# 16 hex digits naming this environment: the recipe version, suite,
# architecture, the sorted package list and the install script, read from
# docker/ or from DIR if given (the copies a build installs from).
ehd_env_hash() {
    local dir=${1:-$ehd_docker_dir}
    {
        printf 'recipe %s\nsuite %s\narch %s\n' "$ehd_recipe_version" "$ehd_suite" "$(ehd_arch)"
        ehd_packages "$dir/packages.txt" | LC_ALL=C sort -u
        cat "$dir/install-packages"
    } | sha256sum | cut -c1-16
}

# True when this system is Debian 13 with every listed package installed.
ehd_native_ok() {
    local codename
    codename=$(. /etc/os-release 2>/dev/null && printf '%s' "${VERSION_CODENAME:-}") || return 1
    [ "$codename" = "$ehd_suite" ] || return 1
    local pkgs status
    mapfile -t pkgs < <(ehd_packages)
    status=$(dpkg-query -W -f='${db:Status-Abbrev}\n' "${pkgs[@]}" 2>/dev/null) || return 1
    [ "$(grep -c '^ii' <<<"$status")" -eq "${#pkgs[@]}" ]
}

ehd_docker_ok() {
    command -v docker >/dev/null 2>&1 && timeout 20 docker info >/dev/null 2>&1
}

# Print docker, native or chroot.
ehd_backend() {
    case "${EHD_ENV:-}" in
        docker|native|chroot) printf '%s\n' "$EHD_ENV"; return ;;
        '') ;;
        *) ehd_die "EHD_ENV='$EHD_ENV' is not one of docker, native, chroot" ;;
    esac
    if ehd_docker_ok; then
        echo docker
    elif ehd_native_ok; then
        echo native
    else
        echo chroot
    fi
}

# Names of the host variables that a command in the environment inherits.
ehd_passthrough_vars() {
    compgen -e | grep -E '^(CI|TZ|PETSC_OPTIONS|(EHD|OMPI|PRTE|OMP|OPENBLAS|PYTEST|HYPOTHESIS)_.*|PMIX_MCA_.*)$' || true
}
