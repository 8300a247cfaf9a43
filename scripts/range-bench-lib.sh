# Shared by loadtest.sh and soak.sh (sourced, not run): nginx serving a directory as the
# reference server, and the wrk script that cycles through a manifest's chunk ranges.

# nginx_conf WORK ROOT PORT WORKERS: writes WORK/nginx.conf serving ROOT on 127.0.0.1:PORT
# (sendfile, keep-alive without a request cap, WORKERS worker processes, pid in WORK).
nginx_conf() {
    local work=$1 root=$2 port=$3 workers=$4 user_line=""
    [ "$(id -u)" = 0 ] && user_line="user root;"
    mkdir -p "$work/nginx-tmp"
    cat > "$work/nginx.conf" <<CONF
$user_line
worker_processes $workers;
daemon on;
pid $work/nginx.pid;
error_log $work/nginx-error.log warn;
events { worker_connections 4096; }
http {
    access_log off;
    sendfile on;
    tcp_nopush on;
    tcp_nodelay on;
    keepalive_requests 1000000;
    keepalive_timeout 75s;
    default_type application/octet-stream;
    client_body_temp_path $work/nginx-tmp/body;
    proxy_temp_path $work/nginx-tmp/proxy;
    fastcgi_temp_path $work/nginx-tmp/fastcgi;
    uwsgi_temp_path $work/nginx-tmp/uwsgi;
    scgi_temp_path $work/nginx-tmp/scgi;
    server {
        listen 127.0.0.1:$port;
        root $root;
        location / { }
    }
}
CONF
}

# ranges_lua MANIFEST: prints a wrk script requesting one chunk range of MANIFEST per request
# (wrk ... -s FILE URL -- PATH), each thread starting at a different chunk.
ranges_lua() {
    echo "local ranges = {"
    jq -r '.chunks[] | "  \"bytes=\(.offset)-\(.offset + .length - 1)\","' "$1"
    echo "}"
    cat <<'LUA'
local counter = 0
function setup(thread)
    thread:set("first", counter)
    counter = counter + 1
end
function init(args)
    path = args[1]
    i = (first * 7) % #ranges
end
function request()
    i = i % #ranges + 1
    return wrk.format("GET", path, { ["Range"] = ranges[i] })
end
LUA
}
