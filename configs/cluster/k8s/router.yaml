# cpgrl zenoh router: Deployment + Service (clients connect to tcp/cpgrl-router:7447) and the
# PVC of its policy store (--store: each run's last policy/final and policy/latest, kept
# across router restarts). The volume is ReadWriteOnce, so the Deployment has one replica
# and the Recreate strategy: the old pod releases the volume before the new one mounts it.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: cpgrl-router-store
  labels: {app: cpgrl, role: router}
spec:
  accessModes: ["ReadWriteOnce"]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: cpgrl-router
  labels: {app: cpgrl, role: router}
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels: {app: cpgrl, role: router}
  template:
    metadata:
      labels: {app: cpgrl, role: router}
    spec:
      # uid/gid 10001 is the image's user cpgrl; fsGroup makes the volume writable for it.
      securityContext: {runAsNonRoot: true, runAsUser: 10001, runAsGroup: 10001, fsGroup: 10001}
      containers:
        - name: router
          # The root Dockerfile builds it (docker build -t cpgrl:latest .); no registry has it.
          image: cpgrl:latest
          imagePullPolicy: IfNotPresent
          command: ["/opt/cpgrl/bin/broker", "--listen", "tcp/0.0.0.0:7447", "--lease-ms", "3000",
                    "--store", "/data/store"]
          ports:
            - containerPort: 7447
              name: zenoh
          volumeMounts:
            - name: store
              mountPath: /data
          resources:
            requests: {cpu: "500m", memory: 256Mi}
      volumes:
        - name: store
          persistentVolumeClaim:
            claimName: cpgrl-router-store
---
apiVersion: v1
kind: Service
metadata:
  name: cpgrl-router
  labels: {app: cpgrl, role: router}
spec:
  selector: {app: cpgrl, role: router}
  ports:
    - name: zenoh
      port: 7447
      targetPort: 7447
