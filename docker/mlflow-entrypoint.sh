#!/bin/sh
# The MLflow server image's entry point: MLflow's basic-auth app, never with a default or empty admin password.
# Writes the auth config (MLFLOW_AUTH_CONFIG_PATH, an ini of mlflow/server/auth/config.py's keys, mode 0600) from
# the environment, then runs `mlflow server "$@"`; the arguments must include `--app-name basic-auth`.
#
#   MLFLOW_AUTH_ADMIN_USERNAME       the admin user (default admin), created on the first start
#   MLFLOW_AUTH_ADMIN_PASSWORD       its password: required, at least 12 characters, not MLflow's old default
#   MLFLOW_AUTH_DATABASE_URI         where users and permissions are kept (compose, k8s: the PostgreSQL database)
#   MLFLOW_AUTH_DEFAULT_PERMISSION   what a user may do where not granted more: READ (default), EDIT, MANAGE,
#                                    NO_PERMISSIONS (MLflow checks the name)
#   MLFLOW_AUTH_CACHE_TTL_SECONDS    how long a worker trusts a checked login (default 60; 0: never). Checking one
#                                    hashes the password (scrypt, slow by design) and a training logs many times a
#                                    second; the price: a changed or deleted password may still work that long
#   MLFLOW_FLASK_SERVER_SECRET_KEY   the basic-auth app's CSRF key: required, the same for every replica
#   MLFLOW_AUTH_CONFIG_PATH          where the ini goes (default /tmp/mlflow-auth/basic_auth.ini)
# The passwords come from a Secret (k8s) or the untracked docker/.env (compose); nothing here holds one.
set -eu

die() {
  echo "mlflow-entrypoint: $*" >&2
  exit 64
}

# A value of the ini must be one line.
one_line() {
  case "$2" in
    *"
"*) die "$1 must be one line" ;;
  esac
}

# An ini value as configparser (which MLflow reads the ini with) reads it back: it interpolates %, so double it.
ini_value() {
  printf '%s' "$1" | sed 's/%/%%/g'
}

app=""
previous=""
for arg in "$@"; do
  case "$arg" in
    --app-name=*) app="${arg#--app-name=}" ;;
    *) if [ "$previous" = "--app-name" ]; then app="$arg"; fi ;;
  esac
  previous="$arg"
done
[ "$app" = "basic-auth" ] || die "this server runs only with MLflow's basic-auth app: pass --app-name basic-auth"

user="${MLFLOW_AUTH_ADMIN_USERNAME:-admin}"
password="${MLFLOW_AUTH_ADMIN_PASSWORD:-}"
database="${MLFLOW_AUTH_DATABASE_URI:-}"
permission="${MLFLOW_AUTH_DEFAULT_PERMISSION:-READ}"
cache_ttl="${MLFLOW_AUTH_CACHE_TTL_SECONDS:-60}"
config="${MLFLOW_AUTH_CONFIG_PATH:-/tmp/mlflow-auth/basic_auth.ini}"

[ -n "$password" ] || die "MLFLOW_AUTH_ADMIN_PASSWORD is empty: set the admin's password (docker/.env or the Secret)"
# The admin password older MLflow versions shipped in basic_auth.ini: publicly known, never accepted here.
[ "$password" != "password1234" ] || die "MLFLOW_AUTH_ADMIN_PASSWORD is MLflow's old default password: choose another"
[ "${#password}" -ge 12 ] || die "MLFLOW_AUTH_ADMIN_PASSWORD is shorter than 12 characters (MLflow's minimum)"
[ -n "${MLFLOW_FLASK_SERVER_SECRET_KEY:-}" ] || die "MLFLOW_FLASK_SERVER_SECRET_KEY is empty: set a random secret"
[ -n "$database" ] || die "MLFLOW_AUTH_DATABASE_URI is empty: name the database of users and permissions"
one_line MLFLOW_AUTH_ADMIN_USERNAME "$user"
one_line MLFLOW_AUTH_ADMIN_PASSWORD "$password"
one_line MLFLOW_AUTH_DATABASE_URI "$database"
one_line MLFLOW_AUTH_DEFAULT_PERMISSION "$permission"
case "$cache_ttl" in
  "" | *[!0-9]*) die "MLFLOW_AUTH_CACHE_TTL_SECONDS=$cache_ttl: a whole number of seconds" ;;
esac

umask 077
mkdir -p "$(dirname "$config")"
{
  printf '[mlflow]\n'
  printf 'default_permission = %s\n' "$(ini_value "$permission")"
  printf 'database_uri = %s\n' "$(ini_value "$database")"
  printf 'admin_username = %s\n' "$(ini_value "$user")"
  printf 'admin_password = %s\n' "$(ini_value "$password")"
  printf 'authorization_function = mlflow.server.auth:authenticate_request_basic_auth\n'
  printf 'auth_cache_ttl_seconds = %s\n' "$cache_ttl"
} >"$config.tmp"
mv "$config.tmp" "$config"
# MLflow reads MLFLOW_AUTH_ADMIN_* before the ini when they are set (an empty one too): set them to what it holds.
export MLFLOW_AUTH_CONFIG_PATH="$config" MLFLOW_AUTH_ADMIN_USERNAME="$user" MLFLOW_AUTH_ADMIN_PASSWORD="$password"
exec mlflow server "$@"
